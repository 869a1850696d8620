"""Depth engines (Layer 3): classical (default, no weights), VGGT and Endo3R adapters (local checkpoint)."""
