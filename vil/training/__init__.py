"""Training data that needs the models: frozen trunks' feature caches, the episode store that serves
normalised batches (camera poses keyed as the encoder reads them), its samplers, and the Lightning data
module that fits the normaliser and the feature statistics."""
