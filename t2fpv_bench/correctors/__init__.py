"""Built-in history correctors (plugins of kind ``corrector``)."""
