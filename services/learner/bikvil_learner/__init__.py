"""bikvil learner: Bi-KVIL task models (HMSR graph, constraints, coordination, VMPs) from demo trajectories.

``learn(demos, settings=None, progress=None, cache=None) -> TaskModel`` is the pure core (``cache``: a
:class:`LearnCache` of demo-local results kept between learns of one task); ``model_to_json`` /
``model_from_json`` the JSON form of the model.
"""
from .cache import LearnCache
from .learn import learn
from .model import model_from_json, model_to_json
from .settings import LearnerError, Settings

__all__ = ["learn", "LearnCache", "LearnerError", "Settings", "model_to_json", "model_from_json"]
