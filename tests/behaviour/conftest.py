"""Real kitchen stores shared by the behaviour tests (built once per session)."""

from __future__ import annotations

from pathlib import Path

import pytest

from roll_cli.stages.run import collect

ROOT = Path(__file__).resolve().parents[2]
GRIP_PLAN = Path(__file__).resolve().parent / "plans" / "grip_contexts.yaml"


@pytest.fixture(scope="session")
def grip_store(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Two runs of grip-practice (4 rounds: 8 reachable and 8 out-of-reach grips) and
    one run of set-the-table (6 grips), no automata: only runs and task trees."""
    db = tmp_path_factory.mktemp("agenda") / "roll.db"
    collect([], GRIP_PLAN, str(db), runs=2, seed=0, args={"rounds": 4})
    collect([], ROOT / "plans" / "set_table.yaml", str(db), runs=1, seed=0)
    return str(db)


@pytest.fixture(scope="session")
def nav_store(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Four random-navigation runs of 12 goals with specs/navigation_time.yaml attached."""
    db = tmp_path_factory.mktemp("nav") / "roll.db"
    collect([ROOT / "specs" / "navigation_time.yaml"], ROOT / "plans" / "random_navigation.yaml", str(db), runs=4,
            seed=0, args={"n": 12})
    return str(db)


@pytest.fixture(scope="session")
def place_store(tmp_path_factory: pytest.TempPathFactory) -> str:
    """A synthetic store: 200 activations of place with grip/release modes (see factories)."""
    from roll_cli.store import open_store
    from tests.behaviour.factories import Truth, synthetic_places, write_run

    db = tmp_path_factory.mktemp("place") / "roll.db"
    with open_store(str(db)) as st:
        write_run(st, synthetic_places(200, 11, Truth()))
    return str(db)


@pytest.fixture(scope="session")
def place_kitchen_store(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Three cook-pasta runs with specs/place.yaml (place with grip and release modes)."""
    db = tmp_path_factory.mktemp("place-kitchen") / "roll.db"
    collect([ROOT / "specs" / "place.yaml"], ROOT / "plans" / "cook_pasta.yaml", str(db), runs=3, seed=0)
    return str(db)
