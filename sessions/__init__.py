"""ExoGlove sessions layer."""
