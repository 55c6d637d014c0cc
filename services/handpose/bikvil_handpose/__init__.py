"""bikvil handpose."""
