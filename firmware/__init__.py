"""ExoGlove firmware layer."""
