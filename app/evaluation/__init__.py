"""Evaluation against ground truth, one module per layer; GT arrives as arguments only."""
