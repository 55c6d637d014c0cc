"""bikvil recorder."""
