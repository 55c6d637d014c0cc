"""bikvil controller."""
