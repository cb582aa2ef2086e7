"""Test-wide settings: no analytics, one BLAS thread, loopback-only helpers."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

# tests/programs/ holds the child programs system tests start (python tests/programs/NAME.py ...):
# scripts, not test modules; --doctest-modules must not import them.
collect_ignore_glob = ["programs/*"]


def _disable_rerun_analytics() -> None:
    """Rerun's CLI turns analytics on at first run; switch it off before anything starts it."""
    exe = shutil.which("rerun")
    cmd = [exe, "analytics", "disable"] if exe else [sys.executable, "-m", "rerun", "analytics", "disable"]
    try:
        subprocess.run(cmd, check=False, capture_output=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        pass


_disable_rerun_analytics()


# System tests in modules that carry no marker of their own yet: each starts CLI processes
# (record / watch / a Rerun server) and waits for them. A module listed with None is slow as a whole.
# Move a name into its file (``@pytest.mark.slow`` / ``pytestmark``) when that file is next edited.
_SYSTEM_TESTS: dict[str, set[str] | None] = {
    "test_stream_watch.py": None,
    "test_security.py": {
        "test_a_running_recorder_with_defaults_only_binds_loopback_and_no_multicast_socket",
        "test_tls_endpoint_from_a_zenoh_config_file_records_everything",
        "test_mutual_tls_lets_in_only_clients_with_a_certificate_from_the_ca",
        "test_puts_and_query_payloads_on_cpa_change_no_result",
        "test_rerun_serve_binds_loopback_only",
    },
    "test_files_damaged.py": {
        "test_a_live_recording_interrupted_by_sigint_is_closed_validly",
        "test_a_live_recording_terminated_by_sigterm_is_closed_validly",
        "test_watch_writing_a_recording_closes_it_validly_on_sigterm",
    },
}


def pytest_collection_modifyitems(config, items):
    import pytest

    for item in items:
        names = _SYSTEM_TESTS.get(item.path.name, ())
        if names is None or getattr(item, "originalname", item.name) in names:
            item.add_marker(pytest.mark.slow)
