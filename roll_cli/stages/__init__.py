"""Stages: the use cases that wire the layers together (and the only code that opens a store)."""
