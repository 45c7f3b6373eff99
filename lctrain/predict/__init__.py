"""`lctrain predict`: the inputs of a checkpoint's recipe (lctrain.data.recipe: how its training
dataset made them) made online from whole drives, the sweep over every vehicle and frame, and its MCAP files."""

from .inputs import InputMaker, sweep_horizon
from .mcap import write_prediction_mcap
from .sweep import Model, PredictReport, load_model, predict, predict_drive, sweep_inputs

__all__ = [
    "InputMaker",
    "Model",
    "PredictReport",
    "load_model",
    "predict",
    "predict_drive",
    "sweep_horizon",
    "sweep_inputs",
    "write_prediction_mcap",
]
