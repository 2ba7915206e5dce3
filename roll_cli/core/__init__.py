"""Frozen records, enums and the error hierarchy shared by every layer."""
