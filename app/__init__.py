"""lesionmap: a lesion-centred spatial record of a recorded colonoscopy."""

__version__ = "0.1.0"
