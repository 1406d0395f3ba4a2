"""The analysis half of comgrasp: session reading and the pure offline replay pipeline."""
