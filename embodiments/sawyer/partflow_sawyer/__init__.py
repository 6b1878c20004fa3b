"""The Sawyer embodiment for partflow (Meta-World's MuJoCo model)."""
