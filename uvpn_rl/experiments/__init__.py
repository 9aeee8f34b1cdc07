"""Experiments built from the parts: the adaptation to inserted walls (paper section 4) and random exploration."""
