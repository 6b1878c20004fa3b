"""partflow backends on 3D geometry: the ``registration`` tracker and the ``retrieval`` video generator."""
