"""The Franka Panda embodiment for partflow: one model (pybullet_data's panda.urdf), one set of kinematic facts, and
drivers that insert it into PyBullet and MuJoCo scenes."""
