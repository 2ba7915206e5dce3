"""Learning: learning problems, training with scikit-learn, skops models, and learned
functions that plans call. Pure: the stages read and write the store and hand in the
abstraction's input conversion and a model source."""

from roll_cli.learning.functions import (
    ChangeTokenSource,
    LearnedFunction,
    ModelSource,
    NoModelError,
    bind_fallbacks,
    compile_fallback,
    learned_function,
    learned_functions,
    predict_args,
    predict_rows,
)
from roll_cli.learning.models import (
    ModelRefused,
    dump_loadable,
    dump_model,
    load_model,
    make_learner,
    resolve_learner,
)
from roll_cli.learning.problem import InputConverter, LearningProblem, make_problem
from roll_cli.learning.spec import LearningSpec, Output, load_learning_spec, parse_learning
from roll_cli.learning.train import TaskKind, TrainedModel, feature_vector, recency_weights, train

__all__ = [
    "ChangeTokenSource",
    "InputConverter",
    "LearnedFunction",
    "LearningProblem",
    "LearningSpec",
    "ModelRefused",
    "ModelSource",
    "NoModelError",
    "Output",
    "TaskKind",
    "TrainedModel",
    "dump_loadable",
    "dump_model",
    "feature_vector",
    "learned_function",
    "bind_fallbacks",
    "compile_fallback",
    "learned_functions",
    "load_learning_spec",
    "load_model",
    "make_learner",
    "make_problem",
    "parse_learning",
    "predict_args",
    "predict_rows",
    "recency_weights",
    "resolve_learner",
    "train",
]
