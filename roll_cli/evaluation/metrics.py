"""Error metrics of predictors against observed outcomes."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class PredictorScore:
    """How well one predictor did on one set of tasks.

    Attributes:
        name: The predictor (a learned model's name or a programmed function).
        n: Number of tasks compared.
        mae: Mean absolute error (the paper's error measure, in the target's unit: seconds).
        rmse: Root mean squared error.
        bias: Mean of prediction minus actual.
        n_train: Training examples behind a learned model (None for programmed functions).
    """

    name: str
    n: int
    mae: float
    rmse: float
    bias: float
    n_train: int | None = None

    def to_json(self) -> dict[str, float | int | str | None]:
        """Plain data."""
        return {"predictor": self.name, "n": self.n, "mae": self.mae, "rmse": self.rmse, "bias": self.bias,
                "n_train": self.n_train}


def score(name: str, predicted: Sequence[float], actual: Sequence[float], n_train: int | None = None) -> PredictorScore:
    """Score predictions against actual values.

    Raises:
        ValueError: if the sequences differ in length or are empty.
    """
    if len(predicted) != len(actual):
        raise ValueError("predicted and actual differ in length")
    if not actual:
        raise ValueError(f"no tasks to score predictor {name!r} on")
    errs = [p - a for p, a in zip(predicted, actual, strict=True)]
    n = len(errs)
    return PredictorScore(name=name, n=n, mae=sum(abs(e) for e in errs) / n,
                          rmse=math.sqrt(sum(e * e for e in errs) / n), bias=sum(errs) / n, n_train=n_train)
