"""bikvil learner."""
