"""ArtiSG's errors survive a process boundary: pickled (as a worker pool does) they come back as themselves."""

import pickle
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import pytest

from artisg.demo.folder import DemoError
from artisg.errors import ArtisgError, InputError, MemoryFileError, UnknownTargetError
from artisg.scan.folder import ScanError
from executor.errors import AmbiguousTarget, CollisionError, IKFailed, LimitViolation, TargetNotFound, Unreachable
from robots.tracking_sphere import MarkerLayoutError

ERRORS = [
    InputError("bad --n"),
    UnknownTargetError("'toaster' names nothing in g.npz", target="toaster", best="stove_0", best_score=0.41,
                       threshold=0.5),
    MemoryFileError("/m.json", "not a memory file"),
    DemoError("/demo", "missing frame image"),
    ScanError("/scan", "frame 3: NaN pose"),
    MarkerLayoutError("/layout.json", "duplicate id 7"),
    TargetNotFound("no node matches 'oven'", target="oven", best_score=0.2, threshold=0.5),
    AmbiguousTarget("door", [("fridge_0/handle_0", 0.81), ("cabinet_0/handle_0", 0.80)], 0.05),
    Unreachable("no base reaches it", best_pos_err_m=0.03, best_rot_err_rad=0.1, n_candidates=12),
    IKFailed("pull", 4, 0.02, 0.1, 0.005, 0.05),
    CollisionError("retreat", -0.002, ("hand", "floor"), self_collision=False),
    LimitViolation("velocity", 3, 17, 2.9, 2.6, stage="pull"),
]


@pytest.mark.parametrize("exc", ERRORS, ids=lambda e: type(e).__name__)
def test_pickle_round_trip_keeps_type_message_and_attributes(exc):
    back = pickle.loads(pickle.dumps(exc))
    assert type(back) is type(exc) and str(back) == str(exc) and back.__dict__ == exc.__dict__
    assert isinstance(back, ArtisgError)


def _raise_demo_error(path: str) -> None:
    raise DemoError(path, "missing frame image")


def test_error_in_a_worker_reaches_the_parent_as_itself():
    """With the default reduction a (path, problem) error could not be rebuilt in the parent, and the pool
    broke (BrokenProcessPool) instead of reporting it."""
    with ProcessPoolExecutor(max_workers=1, mp_context=get_context("spawn")) as pool:
        with pytest.raises(DemoError, match="/demo/7: missing frame image"):
            pool.submit(_raise_demo_error, "/demo/7").result()


def test_an_unknown_target_is_bad_input():
    """The CLI's rule (docs/cli.md): a target that names nothing is an input error, exit 2."""
    assert issubclass(UnknownTargetError, InputError)
