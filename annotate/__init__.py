"""hitme stage: annotate (see README)."""
