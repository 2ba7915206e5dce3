"""Predictors against outcomes: error metrics, the Figure 7 claims, plots and reports."""

from roll_cli.evaluation.metrics import PredictorScore, score

__all__ = ["PredictorScore", "score"]
