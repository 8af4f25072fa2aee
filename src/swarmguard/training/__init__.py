"""Training of the models of normal motion: datasets split by run into training and validation
samples, the Adam loop with early stopping on the validation likelihood, the best model kept,
resumable checkpoints and a log of the curves; and the residual model's fit to simulated
robots' one-step residuals (:func:`fit_residual_model`).
"""

from __future__ import annotations

from swarmguard.training.data import TrainingData, load_training_data, training_data_for
from swarmguard.training.loop import (
    RECOMMENDED_TRAINING,
    TrainingConfig,
    TrainingResult,
    scheduled_learning_rate,
    train,
)
from swarmguard.training.residual import ResidualFit, fit_residual_model, train_residual_model

__all__ = [
    "RECOMMENDED_TRAINING",
    "ResidualFit",
    "TrainingConfig",
    "TrainingData",
    "TrainingResult",
    "fit_residual_model",
    "load_training_data",
    "scheduled_learning_rate",
    "train",
    "train_residual_model",
    "training_data_for",
]
