"""ExoGlove policy layer."""
