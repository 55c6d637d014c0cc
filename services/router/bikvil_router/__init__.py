"""bikvil router."""
