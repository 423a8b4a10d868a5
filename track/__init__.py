"""hitme stage: track (see README)."""
