"""bikvil synth."""
