"""Seeing results: offscreen renders (no GPU, no display needed)."""
