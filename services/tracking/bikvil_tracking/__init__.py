"""bikvil tracking."""
