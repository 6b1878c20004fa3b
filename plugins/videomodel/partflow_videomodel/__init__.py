"""partflow's learned RGBD video model, sized to learn on two CPU cores.

One module per job, none of them imported here (so a future ``plugin.py`` stays cheap to import):

* :mod:`~partflow_videomodel.config` -- ``ModelConfig``, the JSON-serialisable description of a model (no torch import).
* :mod:`~partflow_videomodel.views` -- the part-centred crop of a frame and its intrinsics, and pasting generated crops back.
* :mod:`~partflow_videomodel.normalize` -- RGB, depth and part mask to network channels in [-1, 1] and back.
* :mod:`~partflow_videomodel.unet` -- the factorized spatio-temporal U-Net with task (and timestep) FiLM conditioning.
* :mod:`~partflow_videomodel.objectives` -- the regression and the diffusion (v-prediction, DDIM) objectives.
* :mod:`~partflow_videomodel.checkpoint` -- save and load a model as ``config.json`` + ``model.safetensors``.
"""
