"""PAP pipeline (in progress)."""
