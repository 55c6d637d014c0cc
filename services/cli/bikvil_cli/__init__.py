"""bikvil cli."""
