"""Shared fixtures. The GL context is created in exactly one place (uhi_sim.render.context) and one
session-wide context serves every render test; each test checks that it left no GL error behind."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
REAL_DATA = REPO.parent / "shared" / "real-data"


@pytest.fixture(scope="session")
def _session_ctx():
    from uhi_sim.render.context import create_context

    ctx = create_context()
    yield ctx
    ctx.release()


@pytest.fixture
def ctx(_session_ctx):
    """The real moderngl context on EGL; asserts GL_NO_ERROR before and after the test."""
    assert _session_ctx.error == "GL_NO_ERROR"
    yield _session_ctx
    assert _session_ctx.error == "GL_NO_ERROR"
