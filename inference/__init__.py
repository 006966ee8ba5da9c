"""Inverse identification of the as-ground modification (issue 4)."""
