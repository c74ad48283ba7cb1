"""Frozen backbones whose intermediate hidden states the heads are trained on. Imports torch: load only where needed."""
