"""Layer 4 appearance engines: classical (default, no weights) and the EndoFM adapter (local checkpoint)."""
