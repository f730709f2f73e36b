"""Shared test helpers: the project root and the environment flag for CI."""
import os
from pathlib import Path

import adapgrasp_lite  # noqa: F401  first: it holds numpy to the kernels of every CPU (util.cpu_dispatch)
import pytest

ROOT = Path(__file__).resolve().parents[1]


def in_ci() -> bool:
    """True under CI (the CI variable set to anything but '', '0' or 'false')."""
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false")


def skip_or_fail(reason: str):
    """Skip locally; under CI a missing prerequisite is a failure, not a silent skip."""
    if in_ci():
        pytest.fail(f"{reason} (CI is set, so this is a failure)")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def book_dataset() -> Path:
    """The book profile's generated dataset (`data/generated/book/` under the project home), made
    once per session when it is missing or stale (`artifacts.ensure_dataset`: about 45 s on two
    idle cores; after `bash scripts/book`, or in CI after its book stage, it is reused at once).
    Every test that needs the book's data asks for this fixture, so a fresh clone passes
    `bash scripts/test` without building the book first."""
    from adapgrasp_lite.training import artifacts

    return artifacts.ensure_dataset("book", progress=False)


def sigint_default() -> None:
    """`preexec_fn` of a child that a test stops with SIGINT: a shell's background job (`cmd &`)
    starts with SIGINT ignored, children inherit that, and Python then installs no KeyboardInterrupt
    handler; what the test checks is the tool's answer to Ctrl-C, not its parent's disposition."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture
def one_thread():
    """One intra-op torch thread for the test, restored after it: on a shared, loaded 2-core machine two
    threads spin against each other, and the shipped runs' reduction order is the one-thread order.
    A module uses it with `pytestmark = pytest.mark.usefixtures("one_thread")`."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
