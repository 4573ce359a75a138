"""Mutation survivors of the new metrics / validation code, killed (being written)."""
