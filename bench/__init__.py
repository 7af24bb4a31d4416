"""ExoGlove bench layer."""
