"""Model blobs that are decompression bombs (issue 12, item 5): their sizes are checked from
the zip's central directory before anything is decompressed, wherever a blob is loaded
(`roll evaluate`, learned functions in plans, the loader itself). The bombs are real: a
skops archive whose schema.json unpacks to 1.5 GiB of JSON (valid JSON: the padding is
spaces) from 1.6 MB of deflate, built without ever holding the 1.5 GiB."""

from __future__ import annotations

import io
import os
import shutil
import struct
import subprocess
import sys
import time
import tracemalloc
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import pytest
from sklearn.tree import DecisionTreeRegressor

from roll_cli.learning import load_model
from roll_cli.learning.models import ModelRefused
from roll_cli.store import open_store
from tests.hardening.helpers import PY, ROOT, Project, counts, invoke, make_project, rewrite_schema

GIB = 2**30
MIB = 2**20
#: Peak RSS allowed for a roll process that meets a bomb: well above a plain `roll evaluate`
#: start (sklearn, the toy world, ~300 MB), far below the 1.5 GiB the bomb unpacks to.
RSS_LIMIT_MB = 600

# -- a zip writer for members that are given already compressed ---------------------


def _zip(members: list[tuple[str, int, bytes, int, int]]) -> bytes:
    """A zip archive of (name, method, compressed data, crc32, uncompressed size) members
    (no zip64: every size is below 4 GiB)."""
    out = io.BytesIO()
    central = []
    for name, method, data, crc, size in members:
        raw = name.encode()
        offset = out.tell()
        out.write(struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, method, 0, 0x21, crc, len(data), size,
                              len(raw), 0) + raw)
        out.write(data)
        central.append(struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, method, 0, 0x21, crc, len(data),
                                   size, len(raw), 0, 0, 0, 0, 0, offset) + raw)
    cd_start = out.tell()
    for c in central:
        out.write(c)
    cd_size = out.tell() - cd_start
    out.write(struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members), cd_size, cd_start, 0))
    return out.getvalue()


def _stored(name: str, data: bytes) -> tuple[str, int, bytes, int, int]:
    return (name, zipfile.ZIP_STORED, data, zlib.crc32(data), len(data))


def _deflated_padding(prefix: bytes, pad: int, byte: bytes = b" ") -> tuple[bytes, int, int]:
    """Raw deflate of ``prefix`` followed by ``pad`` copies of ``byte`` (a multiple of
    1 MiB), with its crc32 and size, built from one compressed 1 MiB block repeated (after
    a full flush, deflate blocks do not refer back), so memory stays at a few MB."""
    assert pad % MIB == 0
    chunk = byte * MIB
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    head = c.compress(prefix) + c.flush(zlib.Z_FULL_FLUSH)
    block = c.compress(chunk) + c.flush(zlib.Z_FULL_FLUSH)
    again = c.compress(chunk) + c.flush(zlib.Z_FULL_FLUSH)
    assert block == again
    n = pad // MIB
    crc = zlib.crc32(prefix)
    for _ in range(n):
        crc = zlib.crc32(chunk, crc)
    return head + block * n + c.flush(), crc, len(prefix) + pad


def _members(good: bytes) -> list[tuple[str, int, bytes, int, int]]:
    with zipfile.ZipFile(io.BytesIO(good)) as z:
        return [_stored(i.filename, z.read(i)) for i in z.infolist()]


def schema_bomb(good: bytes, pad: int = 3 * GIB // 2) -> bytes:
    """The model ``good`` with its schema.json padded by ``pad`` spaces (deflated)."""
    out = []
    for m in _members(good):
        if m[0] == "schema.json":
            data, crc, size = _deflated_padding(m[2], pad)
            m = ("schema.json", zipfile.ZIP_DEFLATED, data, crc, size)
        out.append(m)
    return _zip(out)


def _npy(header: bytes, body: bytes = b"", version: int = 1) -> bytes:
    if version == 1:
        return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header + body
    return b"\x93NUMPY\x02\x00" + struct.pack("<I", len(header)) + header + body


def _replace_first_npy(good: bytes, data: bytes) -> bytes:
    out, done = [], False
    for m in _members(good):
        if not done and m[0].endswith(".npy"):
            m, done = _stored(m[0], data), True
        out.append(m)
    assert done
    return _zip(out)


def npy_header_bomb(good: bytes) -> bytes:
    """An array whose .npy header is 4 MiB long (numpy itself stops at 10000 bytes, but
    only after reading it, with a three-line message)."""
    header = b"{'descr': '<f8', 'fortran_order': False, 'shape': (1,), }" + b" " * (4 * MIB) + b"\n"
    return _replace_first_npy(good, _npy(header, b"\0" * 8, version=2))


def npy_shape_bomb(good: bytes) -> bytes:
    """An array that declares 10**10 float64s (80 GB) and holds 8 bytes."""
    header = b"{'descr': '<f8', 'fortran_order': False, 'shape': (10000000000,), }".ljust(118) + b"\n"
    return _replace_first_npy(good, _npy(header, b"\0" * 8))


def total_bomb(good: bytes) -> bytes:
    """300 extra members of 1 MiB each (under the ratio-free size, compressed ~1000 to 1):
    300 MiB in all, over the total cap."""
    data, crc, size = _deflated_padding(b"", MIB, b"\0")
    return _zip([*_members(good), *((f"pad{i}.bin", zipfile.ZIP_DEFLATED, data, crc, size) for i in range(300))])


def ratio_bomb(good: bytes) -> bytes:
    """One extra 64 MiB member of zeros in 64 KB: within the size caps, compressed 1000 to 1."""
    data, crc, size = _deflated_padding(b"", 64 * MIB, b"\0")
    return _zip([*_members(good), ("pad.bin", zipfile.ZIP_DEFLATED, data, crc, size)])


# -- fixtures -------------------------------------------------------------------------


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Project:
    """A toy project with collected experience and one trained model (version 1)."""
    p = make_project(tmp_path_factory.mktemp("trained"))
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(p.root)  # a user works in their project
        for args in (["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy", "--runs", "2",
                      "--store", str(p.db)], ["learn", "--spec", str(p.learning), "--store", str(p.db)]):
            out = invoke(args)
            assert out.exit_code == 0, out.output
    return p


@pytest.fixture(scope="module")
def good() -> bytes:
    """A fitted tree's skops bytes, as roll learn stores them."""
    import numpy as np

    from roll_cli.learning import dump_model

    rng = np.random.default_rng(0)
    x = rng.random((200, 2))
    return dump_model(DecisionTreeRegressor(min_samples_leaf=2).fit(x, x.sum(axis=1)))


@pytest.fixture(scope="module")
def bomb(good: bytes) -> bytes:
    """The reproduction of the issue: 1.6 MB that unpack to 1.5 GiB."""
    b = schema_bomb(good)
    with zipfile.ZipFile(io.BytesIO(b)) as z:  # a real, well-formed archive
        info = z.getinfo("schema.json")
        assert info.file_size > 3 * GIB // 2 and info.compress_size < 2 * MIB
    assert len(b) < 2 * MIB
    return b


# -- the loader -----------------------------------------------------------------------


def test_good_model_still_loads(good: bytes) -> None:
    assert isinstance(load_model(good, DecisionTreeRegressor), DecisionTreeRegressor)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("kind", ["schema", "npy header", "npy shape", "total", "ratio"])
def test_load_model_refuses_bombs_before_reading(kind: str, good: bytes, bomb: bytes) -> None:
    """Each bomb is refused in under 1 s with a one-line message, allocating (Python-side)
    under 16 MB: nothing is decompressed."""
    blob = {"schema": lambda: bomb, "npy header": lambda: npy_header_bomb(good),
            "npy shape": lambda: npy_shape_bomb(good), "total": lambda: total_bomb(good),
            "ratio": lambda: ratio_bomb(good)}[kind]()
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(ModelRefused) as exc:
            load_model(blob, DecisionTreeRegressor)
        elapsed = time.perf_counter() - t0
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    msg = str(exc.value)
    assert "\n" not in msg, msg
    assert "refused" in msg, msg
    assert elapsed < 1.0, elapsed
    assert peak < 16 * MIB, peak


# -- the commands ---------------------------------------------------------------------

_MAXRSS = ("import resource, subprocess, sys\n"
           "r = subprocess.run(sys.argv[1:])\n"
           "print('maxrss_kb', resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, file=sys.stderr)\n"
           "sys.exit(r.returncode)\n")


@dataclass(frozen=True)
class Measured:
    """A finished ``roll`` process: exit code, stdout, stderr lines, seconds, peak RSS (MB)."""

    code: int
    out: str
    err: list[str]
    seconds: float
    rss_mb: int


def _roll_measured(args: list[str], cwd: Path, timeout: float = 90) -> Measured:
    """Run ``roll ARGS`` in a process under a small wrapper that reports its peak RSS."""
    t0 = time.perf_counter()
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    res = subprocess.run([PY, "-c", _MAXRSS, PY, "-m", "roll_cli.cli.app", *args], cwd=cwd, capture_output=True,
                         text=True, timeout=timeout, check=False, env=env)
    elapsed = time.perf_counter() - t0
    lines = res.stderr.splitlines()
    rss = [int(ln.split()[1]) for ln in lines if ln.startswith("maxrss_kb ")]
    rest = [ln for ln in lines if not ln.startswith("maxrss_kb ")]
    kb = rss[0] if sys.platform != "darwin" else rss[0] // 1024  # macOS reports bytes
    return Measured(res.returncode, res.stdout, rest, elapsed, kb // 1024)


def _store_bomb(trained: Project, tmp_path: Path) -> Project:
    """A copy of the trained project whose newest model is the 1.5 GiB schema bomb made
    from its stored model."""
    p = make_project(tmp_path)
    shutil.copy(trained.db, p.db)
    with open_store(str(p.db)) as store:
        good = store.latest_model("nav_time")
        assert good is not None
        store.save_model("nav_time", good.spec_hash, schema_bomb(good.blob), good.metrics, good.trained_on,
                         good.meta)
    return p


@pytest.mark.timeout(240)
def test_evaluate_refuses_a_bomb_model_in_one_line_without_reading_it(trained: Project, tmp_path: Path) -> None:
    """`roll evaluate` with the 1.5 GiB bomb as the newest model: exit 2 and one line (it
    ran 39 s and took 3.4 GB, then exited 0), nothing written, and a peak RSS like a
    plain start of roll (far below the 1.5 GiB it would unpack to)."""
    p = _store_bomb(trained, tmp_path)
    before = counts(p.db)
    m = _roll_measured(["evaluate", "--model", str(p.learning), "--plan", str(p.plan), "--world", "toy",
                        "--store", str(p.db)], cwd=p.root)
    assert m.code == 2, m
    assert len(m.err) == 1 and m.err[0].startswith("error:"), m.err
    assert "refused" in m.err[0] and "schema.json" in m.err[0], m.err
    assert m.rss_mb < RSS_LIMIT_MB, m
    assert counts(p.db) == before
    print(f"evaluate with a 1.5 GiB bomb: exit {m.code} in {m.seconds:.1f} s (whole process), "
          f"peak RSS {m.rss_mb} MB")


@pytest.mark.timeout(240)
def test_plan_calling_a_bomb_model_gets_no_model(trained: Project, tmp_path: Path) -> None:
    """A plan whose learned function's newest model is the bomb: the function is refused
    (a `no-model` failure of the plan), without unpacking it."""
    p = _store_bomb(trained, tmp_path)
    plan = p.root / "uses.yaml"
    plan.write_text("plans:\n  p:\n    body:\n      - let: {eta: \"nav_time(fluent('robot'), 'counter', false)\"}\n"
                    "      - return: eta\n")
    m = _roll_measured(["run", str(plan), "--world", "toy", "--store", str(p.db), "--learned", str(p.learning),
                        "--json"], cwd=p.root)
    assert m.code == 1, m
    assert '"failure_class": "no-model"' in m.out, m.out
    assert m.rss_mb < RSS_LIMIT_MB, m
    import sqlite3

    with sqlite3.connect(f"file:{p.db}?mode=ro", uri=True) as c:
        why = c.execute("select failure_message from tasks where failure_class = 'no-model' "
                        "order by run_id desc limit 1").fetchone()[0]
    assert "refused" in why and "schema.json" in why and "\n" not in why, why


# -- the paper's learners (issue 17): the widened trust list is exact ---------------

def _fit_paper(kind: str):  # noqa: ANN202 - any fitted estimator
    """A small fitted model of each learner the paper names, and of a few variants whose
    dumps need the other listed types (losses, distance metrics, kernels)."""
    import numpy as np
    from sklearn.ensemble import HistGradientBoostingRegressor, RandomForestRegressor
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process import kernels as K
    from sklearn.neighbors import KNeighborsRegressor
    from sklearn.neural_network import MLPClassifier, MLPRegressor
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC, SVR

    rng = np.random.default_rng(0)
    X = rng.normal(size=(80, 3))
    y = 2 * X[:, 0] + rng.normal(size=80) * 0.1
    made = {
        "mlp": lambda: MLPRegressor(hidden_layer_sizes=(4,), max_iter=20, random_state=0),
        "mlp-sgd": lambda: MLPRegressor(hidden_layer_sizes=(4,), solver="sgd", max_iter=20, random_state=0),
        "mlp-classifier": lambda: MLPClassifier(hidden_layer_sizes=(4,), max_iter=20, random_state=0),
        "svr": lambda: Pipeline([("scale", StandardScaler()), ("svr", SVR())]),
        "svc": lambda: Pipeline([("scale", StandardScaler()), ("svc", SVC(probability=True))]),
        "hgb": lambda: HistGradientBoostingRegressor(max_iter=5, random_state=0),
        "hgb-absolute": lambda: HistGradientBoostingRegressor(max_iter=5, loss="absolute_error"),
        "hgb-quantile": lambda: HistGradientBoostingRegressor(max_iter=5, loss="quantile", quantile=0.9),
        "hgb-poisson": lambda: HistGradientBoostingRegressor(max_iter=5, loss="poisson"),
        "hgb-gamma": lambda: HistGradientBoostingRegressor(max_iter=5, loss="gamma"),
        "knn": lambda: KNeighborsRegressor(),
        "knn-manhattan": lambda: KNeighborsRegressor(p=1),
        "knn-minkowski": lambda: KNeighborsRegressor(p=3),
        "knn-chebyshev": lambda: KNeighborsRegressor(metric="chebyshev"),
        "gpr": lambda: GaussianProcessRegressor(),
        "gpr-kernels": lambda: GaussianProcessRegressor(
            kernel=K.ConstantKernel() * K.Matern() + K.RationalQuadratic() + K.DotProduct() ** 2 + K.WhiteKernel(),
            alpha=1.0),
        "forest": lambda: RandomForestRegressor(n_estimators=3, random_state=0),
    }
    est = made[kind]()
    target = (y > 0).astype(int) if kind in ("mlp-classifier", "svc") else y
    if kind in ("hgb-poisson", "hgb-gamma"):
        target = np.abs(y) + 0.1
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return est.fit(X, target)


PAPER_KINDS = ["mlp", "mlp-sgd", "mlp-classifier", "svr", "svc", "hgb", "hgb-absolute", "hgb-quantile",
               "hgb-poisson", "hgb-gamma", "knn", "knn-manhattan", "knn-minkowski", "knn-chebyshev", "gpr",
               "gpr-kernels", "forest"]


@pytest.fixture(scope="module")
def paper_blobs() -> dict[str, tuple[bytes, type]]:
    from roll_cli.learning.models import dump_model

    out = {}
    for kind in PAPER_KINDS:
        est = _fit_paper(kind)
        out[kind] = (dump_model(est), type(est))
    return out


@pytest.mark.parametrize("kind", PAPER_KINDS)
def test_paper_learners_load_with_the_trusted_loader(kind: str, paper_blobs: dict[str, tuple[bytes, type]]) -> None:
    import numpy as np

    blob, cls = paper_blobs[kind]
    model = load_model(blob, cls)
    assert type(model) is cls
    assert np.all(np.isfinite(model.predict(np.zeros((2, 3)))))


def test_every_listed_type_is_in_some_model(paper_blobs: dict[str, tuple[bytes, type]]) -> None:
    """The list is reviewed, not grown by guessing: every type it names (but the old
    ones) is in the dump of one of the learners above."""
    from roll_cli.learning.models import TRUSTED_PLAIN_TYPES, TRUSTED_SUPPORT_TYPES, _types_in

    seen: set[str] = set()
    for blob, _ in paper_blobs.values():
        seen |= _types_in(zipfile.ZipFile(io.BytesIO(blob)))
    added = {t for t in TRUSTED_SUPPORT_TYPES | TRUSTED_PLAIN_TYPES
             if t.startswith(("sklearn.neural_network.", "sklearn.ensemble._hist", "sklearn.gaussian_process.",
                              "numpy.uint64", "numpy.random._generator.", "sklearn._loss.loss.AbsoluteError",
                              "sklearn._loss.loss.Pinball", "sklearn._loss.loss.HalfPoisson",
                              "sklearn._loss.loss.HalfGamma", "sklearn._loss.link.LogLink"))
             or t.endswith(("ManhattanDistance64", "MinkowskiDistance64", "ChebyshevDistance64"))}
    assert len(added) >= 20
    assert added - seen == set()


def _nodes(schema: object):  # noqa: ANN202 - the schema's object nodes
    stack = [schema]
    while stack:
        o = stack.pop()
        if isinstance(o, dict):
            if "__class__" in o:
                yield o
            stack.extend(o.values())
        elif isinstance(o, list):
            stack.extend(o)


def _rename(module: str, cls: str, to_module: str, to_cls: str):  # noqa: ANN202
    def change(schema: dict) -> None:
        hits = [n for n in _nodes(schema) if n.get("__module__") == module and n["__class__"] == cls]
        assert hits, (module, cls)
        for n in hits:
            n["__module__"], n["__class__"] = to_module, to_cls
    return change


MARKER_17 = Path("/tmp/roll-h10-pwned")


def _json_str(text: str, i: int) -> dict:
    import json as _json

    return {"__class__": "str", "__module__": "builtins", "__loader__": "JsonNode", "content": _json.dumps(text),
            "is_json": True, "__id__": 10**9 + i}


def _reduce_trick(module: str, cls: str):  # noqa: ANN202
    """Replace the MLP's optimizer by a skops reduce node that calls ``module.cls`` with a
    shell command (what a pickle ``__reduce__`` does)."""
    def change(schema: dict) -> None:
        opt = next(n for n in _nodes(schema) if n["__class__"] == "AdamOptimizer")
        opt.clear()
        opt.update({"__class__": cls, "__module__": module, "__loader__": "ReduceNode", "__id__": 10**9,
                    "__reduce__": {"args": {"__class__": "tuple", "__module__": "builtins",
                                            "__loader__": "TupleNode", "__id__": 10**9 + 1,
                                            "content": [_json_str(f"touch {MARKER_17}", 2)]}},
                    "content": {"__class__": "dict", "__module__": "builtins", "__loader__": "DictNode",
                                "__id__": 10**9 + 3, "content": {}}})
    return change


def _bit_generator(name: str):  # noqa: ANN202
    import json as _json

    def change(schema: dict) -> None:
        gen = next(n for n in _nodes(schema) if n["__class__"] == "Generator")
        gen["content"]["bit_generator"]["content"]["bit_generator"]["content"] = _json.dumps(name)
    return change


def _with_evil_attribute(blob: bytes) -> bytes:
    """A fitted MLP with an attribute whose class pickles to ``os.system``."""
    from roll_cli.learning.models import dump_model

    est = _fit_paper("mlp")
    est.evil_ = _Evil17()
    return dump_model(est)


class _Evil17:
    def __reduce__(self) -> tuple:  # type: ignore[type-arg]
        return (os.system, (f"touch {MARKER_17}",))


def _other_types() -> dict[str, tuple[bytes, type]]:
    """Real models whose dumps carry types outside the list: refused."""
    import numpy as np
    from sklearn.ensemble import HistGradientBoostingRegressor
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import PairwiseKernel
    from sklearn.neighbors import KNeighborsRegressor

    from roll_cli.learning.models import dump_model

    rng = np.random.default_rng(1)
    X = rng.normal(size=(60, 2))
    y = X[:, 0]
    Xc = np.c_[X, (X[:, 1] > 0).astype(float)]
    made = {
        "hgb with categorical features (functools.partial)":
            HistGradientBoostingRegressor(max_iter=3, categorical_features=[2]).fit(Xc, y),
        "knn with the haversine metric": KNeighborsRegressor(metric="haversine").fit(X, y),
        "gpr with an unlisted kernel": GaussianProcessRegressor(kernel=PairwiseKernel()).fit(X, y),
    }
    return {k: (dump_model(v), type(v)) for k, v in made.items()}


def test_types_outside_the_list_and_reduce_tricks_are_refused(paper_blobs: dict[str, tuple[bytes, type]]) -> None:
    import pickle

    MARKER_17.unlink(missing_ok=True)
    mlp, mlp_cls = paper_blobs["mlp"]
    hgb, hgb_cls = paper_blobs["hgb"]
    gpr, gpr_cls = paper_blobs["gpr"]
    knn, knn_cls = paper_blobs["knn"]
    opt = "sklearn.neural_network._stochastic_optimizers"
    cases: dict[str, tuple[bytes, type, str]] = {
        # a sibling of a listed type in the same module: the list is by exact name
        "optimizer renamed to its base class": (
            rewrite_schema(mlp, _rename(opt, "AdamOptimizer", opt, "BaseOptimizer")), mlp_cls, "BaseOptimizer"),
        "tree predictor renamed to a grower": (
            rewrite_schema(hgb, _rename("sklearn.ensemble._hist_gradient_boosting.predictor", "TreePredictor",
                                      "sklearn.ensemble._hist_gradient_boosting.grower", "TreeGrower")),
            hgb_cls, "TreeGrower"),
        "kernel renamed to CompoundKernel": (
            rewrite_schema(gpr, _rename("sklearn.gaussian_process.kernels", "RBF", "sklearn.gaussian_process.kernels",
                                      "CompoundKernel")), gpr_cls, "CompoundKernel"),
        "distance metric renamed to Haversine": (
            rewrite_schema(knn, _rename("sklearn.metrics._dist_metrics", "EuclideanDistance64",
                                      "sklearn.metrics._dist_metrics", "HaversineDistance64")),
            knn_cls, "HaversineDistance64"),
        "uint64 renamed to numpy.memmap": (
            rewrite_schema(hgb, _rename("numpy", "uint64", "numpy", "memmap")), hgb_cls, "numpy.memmap"),
        # the generator's bit generator is a name numpy looks up and calls
        "bit generator named numpy.random.seed": (rewrite_schema(hgb, _bit_generator("seed")), hgb_cls,
                                                  "numpy.random.seed"),
        # __reduce__ tricks: what pickle would call, through skops' reduce node
        "reduce node calling os.system": (rewrite_schema(mlp, _reduce_trick("os", "system")), mlp_cls, "os.system"),
        "reduce node calling builtins.exec": (rewrite_schema(mlp, _reduce_trick("builtins", "exec")), mlp_cls,
                                              "builtins.exec"),
        "reduce node calling a listed name's module": (
            rewrite_schema(mlp, _reduce_trick(opt, "np")), mlp_cls, f"{opt}.np"),
        "attribute with a __reduce__ to os.system": (_with_evil_attribute(mlp), mlp_cls, "_Evil17"),
        "a pickle of the model": (pickle.dumps(_fit_paper("mlp")), mlp_cls, "not a skops archive"),
    }
    for name, (blob, cls) in _other_types().items():
        cases[name] = (blob, cls, "untrusted types")
    for name, (blob, cls, why) in cases.items():
        with pytest.raises(ModelRefused, match=why.replace(".", r"\.")):
            load_model(blob, cls)
        assert not MARKER_17.exists(), name


def test_a_learner_whose_model_would_be_refused_stores_nothing() -> None:
    """``roll learn``'s check: HistGradientBoosting with categorical features dumps a
    ``functools.partial``; the learner is refused with the type named."""
    import numpy as np
    from sklearn.ensemble import HistGradientBoostingRegressor

    from roll_cli.core.errors import LearningError
    from roll_cli.learning.models import dump_loadable

    X = np.c_[np.random.default_rng(2).normal(size=(40, 1)), np.arange(40) % 2]
    est = HistGradientBoostingRegressor(max_iter=3, categorical_features=[1]).fit(X, X[:, 0])
    with pytest.raises(LearningError, match="functools.partial"):
        dump_loadable(est, HistGradientBoostingRegressor)
