"""Readers of the capture formats people record in, each into the twin capture layout (twin/capture.py)."""
