"""``clothcap bench acquire --scene``: the CLI's scene names are the benchmark's, and an
unknown scene is refused before any capture is made."""

from __future__ import annotations

import pytest

from clothcap.bench.acquire import bench_acquire
from clothcap.bench.scenes import ACQUIRE_SCENES
from clothcap.cli.bench import ACQUIRE_SCENE_NAMES
from tests._cli_checks import _cli, _no_traceback


def test_the_cli_offers_exactly_the_benchmark_scenes():
    assert ACQUIRE_SCENE_NAMES == tuple(ACQUIRE_SCENES)


def test_an_unknown_scene_is_refused_before_anything_is_made(tmp_path):
    cache = tmp_path / "bench"
    result = _cli("bench", "acquire", "--scene", "sheet", "--cache", cache)
    _no_traceback(result)
    assert result.exit_code == 2 and "'sheet' is not one of" in result.output + result.stderr
    with pytest.raises(ValueError, match="unknown benchmark scene 'sheet'"):
        bench_acquire(cache, scenes=["pants", "sheet"])
    assert not cache.exists()
