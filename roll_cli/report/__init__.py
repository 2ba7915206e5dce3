"""Self-contained HTML reports of an experience store (``roll report``)."""
