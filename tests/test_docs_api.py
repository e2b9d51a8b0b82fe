"""The examples of docs/api.md and of tuner.api's docstrings, run as doctests: the documented API does what it says."""

from __future__ import annotations

import doctest

import pytest

import tuner.api
from support import REPO

FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def test_the_api_docstrings_examples_hold():
    result = doctest.testmod(tuner.api, optionflags=FLAGS)
    assert result.attempted >= 10 and result.failed == 0


@pytest.mark.slow
def test_docs_api_md_examples_hold():
    """A design, an export and a 500-scenario sweep: a minute or two."""
    result = doctest.testfile(str(REPO / "docs" / "api.md"), module_relative=False, optionflags=FLAGS)
    assert result.attempted >= 30 and result.failed == 0
