"""Dense Object Nets: a small fully-convolutional descriptor network trained per object category.

- :mod:`.net` the network; :mod:`.views` reading the multi-view renders and finding pixel matches;
- :mod:`.train` pixelwise contrastive training and evaluation; :mod:`.model` checkpoints (save, load, cache);
- :mod:`.points` candidate points: sampling in the first demo and descriptor matching inside a mask.
"""
from .model import DonModel, DonModelError, load_model, model_path  # noqa: F401
