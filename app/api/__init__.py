"""HTTP layer: thin routers over models, workers and pipeline functions."""
