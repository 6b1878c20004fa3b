"""Oracle backends: ground truth from the suite's simulator, labelled as oracles in every output.

They work with any :class:`partflow.interfaces.Scene` and are the ceiling the learned and classical backends are
measured against.
"""
