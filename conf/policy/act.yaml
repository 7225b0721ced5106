# ACT as the VIL authors' code configures it (chunk 100, hidden 512, feed-forward 3200, 8 heads,
# 4 encoder layers, dropout 0.1, kl_weight 10; the ACT and VIL repositories); presets scale it down.
_target_: vil.models.act.ACT
name: act
chunk_size: 100
crop: null              # [h, w]: centre crop before the backbones (Diffusion Policy uses [224, 224])
hidden: 512
ff: 3200
heads: 8
n_encoder_layers: 4
n_decoder_layers: 1     # ACT's code: 7 layers of which only the first reached the head; 1 = what it trained
n_vae_layers: 4
latent_dim: 32
dropout: 0.1
kl_weight: 10.0
optimizer:
  _target_: torch.optim.AdamW
  _partial_: true
  lr: 1.0e-5
  weight_decay: 1.0e-4
lr_backbone: 5.0e-6
lr_schedule: constant  # constant | cosine (decay to 0 at the last step, after warm-up)
warmup_steps: 0
init: torch             # torch: PyTorch's default init, small learned embeddings | lerobot: Xavier-uniform
                        # transformer weights, N(0, 1) learned embeddings (LeRobot's ACT)
decoder_norm: false     # a final LayerNorm after the decoder layers (LeRobot's ACT)
l1_reduction: valid     # valid: L1 mean over unpadded chunk entries | all: over every entry (LeRobot's ACT)
budgets:                # what a recipe of conf/train_recipe/ means for this policy (read there, not in the identity)
  lerobot: {batch_size: 8, max_steps: 3000, lr: 1.0e-4, lr_backbone: 1.0e-4, lr_schedule: constant, warmup_steps: 0}
query_every: 35         # evaluation: execute 35 of each chunk, then re-query (the authors' sim protocol)
ema_power: null         # null: no weight averaging (ACT)
