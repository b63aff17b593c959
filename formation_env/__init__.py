"""formation-env."""
