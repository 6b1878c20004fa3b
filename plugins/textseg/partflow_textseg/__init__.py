"""partflow-textseg: the ``text-seg`` segmenter (task sentence + RGBD -> part mask), ``partflow train-seg`` and
``partflow seg-report``. Importing this package is cheap: torch and the sentence encoder load when they are needed."""
