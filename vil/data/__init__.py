"""Episode files, collection, the training data module and normaliser."""
