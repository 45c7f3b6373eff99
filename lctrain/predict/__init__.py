"""`lctrain predict`: a checkpoint's recipe (how its training dataset made inputs), the same inputs
made online from whole drives, the sweep over every vehicle and frame, and its MCAP files."""

from .inputs import InputMaker, sweep_horizon
from .mcap import write_prediction_mcap
from .recipe import Recipe, recipe_from_checkpoint, recipe_from_manifest, refuse_differences
from .sweep import Model, PredictReport, load_model, predict, predict_drive, sweep_inputs

__all__ = [
    "InputMaker",
    "Model",
    "PredictReport",
    "Recipe",
    "load_model",
    "predict",
    "predict_drive",
    "recipe_from_checkpoint",
    "recipe_from_manifest",
    "refuse_differences",
    "sweep_horizon",
    "sweep_inputs",
    "write_prediction_mcap",
]
