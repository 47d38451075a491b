"""Shared test setup: CPU, float32, a fixed hypothesis profile, and one compilation cache per
test session.

Many tests compile the same programs (the tiny preset's training chunk, the MJX step, the tree
executor) in different processes: pytest-xdist's workers and the CLI commands tests start. The
pytest process that starts the session makes one fresh temporary directory for JAX's persistent
compilation cache, hands it to every process it starts through JAX_COMPILATION_CACHE_DIR (the
workers and the CLI inherit the environment), and deletes it at exit, so a session never reads
programs compiled by an earlier one. The CLI's own cache (ebt_jax.cli, ~/.cache) stays off.

Under pytest-xdist (`--dist loadgroup`, set in pyproject.toml) each test file runs on one worker,
so a module-scoped fixture (a trained run, a compiled rollout) is built once, not once per worker
that happens to get one of its tests; a folder whose conftest.py holds session fixtures (the
tiny Table I run of tests/experiments, the compiled envs of tests/envs) is one group for the same
reason. A test's own `xdist_group` mark wins.
"""

import atexit
import os
import shutil
import tempfile
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# tests never read or write the user's cache (ebt_jax.cli); the session's own is set below
os.environ["EBT_JAX_CACHE_DIR"] = "off"
if "PYTEST_XDIST_WORKER" not in os.environ and "EBT_TEST_SESSION_CACHE" not in os.environ:
    _cache = tempfile.mkdtemp(prefix="ebt-jax-test-xla-")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ["EBT_TEST_SESSION_CACHE"] = _cache
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache

import jax  # noqa: E402
import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

jax.config.update("jax_enable_x64", False)

settings.register_profile("ci", deadline=None, print_blob=True)
settings.load_profile("ci")


TESTS = Path(__file__).parent


def xdist_group_of(path: Path) -> str:
    """The worker group of a test file: its folder where that folder's conftest.py shares
    session fixtures among the files, else the file itself (its module fixtures)."""
    folder = path.parent
    if folder != TESTS and (folder / "conftest.py").exists():
        return folder.relative_to(TESTS).as_posix()
    return path.relative_to(TESTS).as_posix()


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("xdist_group") is None and TESTS in item.path.parents:
            item.add_marker(pytest.mark.xdist_group(xdist_group_of(item.path)))


@pytest.fixture
def cli_help(capsys, monkeypatch):
    """``cli_help(*command, columns=200)``: the stdout of ``ebt-jax <command> --help`` run in
    this process (one subprocess smoke test of the entry point is in tests/train/test_train.py),
    after a zero exit."""
    from ebt_jax import cli

    def run(*command: str, columns: int = 200) -> str:
        monkeypatch.setenv("COLUMNS", str(columns))
        with pytest.raises(SystemExit) as exit_:
            cli.main([*command, "--help"])
        assert exit_.value.code in (0, None)
        return capsys.readouterr().out

    return run
