"""ExoGlove sim layer."""
