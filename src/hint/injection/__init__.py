"""How: highlight, patch prior, attention bias engine, policy adapters."""
