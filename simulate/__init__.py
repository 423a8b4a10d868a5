"""hitme stage: simulate (see README)."""
