"""hitme stage: estimate (see README)."""
