import os

os.environ.setdefault("MPLBACKEND", "Agg")  # headless rendering in every test

import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="session")
def _sb3_log_folder(tmp_path_factory):
    """SB3 models built directly in tests log to $SB3_LOGDIR (default: a new
    /tmp/SB3-<date> folder per learn() call); keep them in pytest's own
    temporary tree, which pytest prunes."""
    os.environ.setdefault("SB3_LOGDIR", str(tmp_path_factory.mktemp("sb3-logs")))
