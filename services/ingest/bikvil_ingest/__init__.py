"""bikvil ingest."""
