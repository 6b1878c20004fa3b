"""partflow's learned RGBD video model, sized to learn on two CPU cores.

One module per job, none of them imported here (so ``plugin.py`` stays cheap to import):

* :mod:`~partflow_videomodel.config` -- ``ModelConfig``, the JSON-serialisable description of a model (no torch import).
* :mod:`~partflow_videomodel.views` -- the part-centred crop of a frame and its intrinsics, and pasting generated crops back.
* :mod:`~partflow_videomodel.normalize` -- RGB, depth and part mask to network channels in [-1, 1] and back.
* :mod:`~partflow_videomodel.unet` -- the factorized spatio-temporal U-Net with task (and timestep) FiLM conditioning.
* :mod:`~partflow_videomodel.objectives` -- the regression and the diffusion (v-prediction, DDIM) objectives.
* :mod:`~partflow_videomodel.checkpoint` -- save and load a model as ``config.json`` + ``model.safetensors``, with clear
  errors for missing, corrupt or mismatched files.
* :mod:`~partflow_videomodel.data` -- recorded clips (``partflow record``) -> part-centred, encoded training examples.
* :mod:`~partflow_videomodel.train` -- ``train()``: AdamW + EMA, resumable checkpoints, the trained model folder.
* :mod:`~partflow_videomodel.trainconfig` -- the TOML file of ``partflow train`` (no torch).
* :mod:`~partflow_videomodel.generators` -- the ``regression`` and ``diffusion`` video-generator backends.
* :mod:`~partflow_videomodel.params` and :mod:`~partflow_videomodel.plugin` -- their parameters and registration (no torch).
"""
