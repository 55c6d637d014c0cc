"""bikvil CLI: embedded stack (up/status), plugins from the installed packages."""
