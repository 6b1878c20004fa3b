"""partflow backends that read their input from files (no simulator): ``recorded`` and ``file-mask``."""
