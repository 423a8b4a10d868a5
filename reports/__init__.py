"""hitme stage: reports (see README)."""
