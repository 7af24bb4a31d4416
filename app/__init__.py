"""ExoGlove app layer."""
