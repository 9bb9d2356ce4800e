"""Reserved layer: see README (filled by later issues)."""
