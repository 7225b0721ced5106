# @package _global_
# The robustness study (experiments/robustness/README.md) as a Hydra multirun: each mechanism overlay
# on `act`, x training seed, on the cube; the random-init baselines `act` (mechanism=none) and `vil`
# are cells of the same folder. Every cell trains, evaluates same / symmetric / novel (20 trials from
# evaluation seed 1000, the protocol of Table I) and records result.json; at the end a callback writes
# robustness.md / .csv / .tex / .json / .png into the sweep folder.
#   python -m vil.sweep -m +sweep=robustness                                 # all mechanisms, seeds 0-2
#   python -m vil.sweep -m +sweep=robustness mechanism=plucker,multiview seed=0
#   python -m vil.sweep -m +sweep=robustness experiment=vil mechanism=none   # the second baseline
#   python -m vil.sweep -m +sweep=robustness mechanism=plucker sweep.conditions=[same,symmetric,novel,grid]
#   python -m vil.sweep -m +sweep=robustness task=insertion mechanism=none,view_stable,view_stable_objects,multiview,hires   # on insertion (multiview: python -m vil.collect task=insertion data=multiview; hires: ... data.height=192 data.width=256)
# `pretrain` (and `pretrain_appearance`, `pretrain_wide_appearance`) need `python -m vil.pretrain
# mechanism=<it>` first (their cells fail with that message otherwise, and a rerun completes it).
# Cells are named by their overrides, so reruns skip finished cells; the report with the
# pre-registered verdicts: python -m experiments.robustness.report.
defaults:
  - table1   # the same cell protocol and naming
  - _self_

sweep:
  name: robustness
  horizons: null   # its protocol is the task's own episode length (Table I's 700-step insertion extra is not)
  labels:          # beside Table I's (act, vil)
    act+augment: ACT + augment
    act+plucker: ACT + plucker
    act+view_stable: ACT + view_stable
    act+pretrain: ACT + pretrain
    act+pretrain_wide: ACT + pretrain_wide
    act+pretrain_appearance: ACT + pretrain_appearance
    act+pretrain_wide_appearance: ACT + pretrain_wide_appearance
    act+multiview: ACT + multiview
    act+arm_removal: ACT + arm_removal
    act+view_stable_objects: ACT + view_stable_objects
    act+hires: ACT + hires
  table:
    stem: robustness
    title: Viewpoint robustness without ImageNet weights (experiments/robustness/)
    # the random-init baselines, then each mechanism on `act` in the order of the pre-registration;
    # arm removal, view_stable_objects and hires (added post hoc) last
    rows: [act, vil, act+augment, act+plucker, act+view_stable, act+pretrain, act+pretrain_wide,
           act+pretrain_appearance, act+pretrain_wide_appearance, act+multiview, act+arm_removal,
           act+view_stable_objects, act+hires]
    others: ["*+*"]   # any other method with a mechanism overlay (merged folders hold Table I's methods too)
    tasks: null       # the tasks the folders hold (the cube; insertion for the best mechanism)
    comparisons: []   # the study's verdicts: python -m experiments.robustness.report
    compute: false

hydra:
  sweeper:
    params:
      experiment: act
      mechanism: none,augment,plucker,view_stable,pretrain,pretrain_appearance,pretrain_wide_appearance,multiview,arm_removal
      task: transfer_cube
      seed: 0,1,2
  callbacks:
    table1:
      _target_: vil.table.TableCallback
      layout: robustness
