"""The bus between guidance and robots (in-process by default) and its message types."""
