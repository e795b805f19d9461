"""Bispectral BRRDF of fluorescent materials (seed ch. 4): data model, planning, rendering."""
