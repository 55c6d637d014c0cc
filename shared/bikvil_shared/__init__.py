"""bikvil common library: bus, configuration, logging, geometry helpers and data formats."""
