"""Scene validation: unknown keys (with suggestions), wrong types, out-of-range values."""

import pytest

from pntwrks_warp.errors import InvalidSceneError, PntwrksError
from pntwrks_warp.scene import builtin_scenes, load_scene, parse_scene

BASE = """
[scene]
dim = 2
[domain]
lo = [0.0, 0.0]
hi = [1.0, 1.0]
[particles]
spacing = 0.05
"""


def err(text):
    with pytest.raises(InvalidSceneError) as e:
        parse_scene(BASE + text)
    return str(e.value)


def test_valid_minimal_scene_gets_defaults():
    s = parse_scene(BASE)
    assert s.scene.model == "tracers" and s.domain.periodic == [False, False]
    assert s.neighbors.support == 2.0 and s.output.fields == ["phase"]


def test_unknown_key_suggests_near_match():
    assert "unknown key 'time.t_ned'" in err("[time]\nt_ned = 1.0\n") and "did you mean 't_end'" in err("[time]\nt_ned = 1.0\n")
    assert "did you mean 'neighbors'" in err("[neighbours]\nsupport = 2.0\n")


def test_wrong_type_names_key():
    m = err("[time]\nt_end = 'long'\n")
    assert "time.t_end" in m and "expected a number" in m
    assert "output.usd" in err("[output]\nusd = 1\n")
    assert "phases" in err("phases = 3\n")


def test_out_of_range_and_choices():
    m = err("[time]\ncfl = 2.0\n")
    assert "time.cfl" in m and "maximum" in m
    m = err("[motion]\nscheme = 'ab3'\n")
    assert "motion.scheme" in m and "did you mean 'ab2'" in m
    assert "must be greater than 0.0" in err("[motion]\nperiod = 0.0\n")


def test_duplicate_table_key_rejected():
    # 'particles' appears in BASE already: TOML forbids defining it twice
    assert "not valid TOML" in err("[particles]\njitter = 0.1\n")


def test_dimension_consistency():
    assert "expected 2 entries" in err("[[phases]]\ncenter = [0.5, 0.5, 0.5]\nradius = 0.1\n")
    assert "a ball region needs 'radius'" in err("[[phases]]\ncenter = [0.5, 0.5]\n")
    assert "needs scene.dim = 3" in err("[motion]\nvelocity = 'deformation_3d'\n")


def test_color_by_must_be_written():
    assert "output.color_by" in err("[output]\nfields = ['phase']\ncolor_by = 'color'\n")


def test_error_is_value_error_and_pntwrks_error():
    with pytest.raises(ValueError):
        parse_scene(BASE + "[time]\nt_end = -1.0\n")
    with pytest.raises(PntwrksError):
        parse_scene(BASE + "[time]\nt_end = -1.0\n")


def test_builtin_default_scene_loads():
    assert "vortex2d" in builtin_scenes()
    s = load_scene()
    assert s.scene.dim == 2 and s.source.startswith("#")
    with pytest.raises(InvalidSceneError, match="built-in"):
        load_scene("no-such-scene")


def test_neighbour_grid_keys_reach_the_lists(tmp_path):
    """neighbors.grid / cell_split: checked at parsing, passed to the model's NeighborList."""
    from pntwrks_warp.simulation import Simulation

    assert "neighbors.grid" in err("[neighbors]\ngrid = 'octree'\n")
    assert "neighbors.cell_split" in err("[neighbors]\ncell_split = 5\n")
    for grid, split in (("hash", 2), ("cells", 3)):
        sc = load_scene("heat")
        sc.particles.spacing = 0.1
        sc.neighbors.grid, sc.neighbors.cell_split = grid, split
        sim = Simulation(sc, device="cpu", out=tmp_path / grid, progress=False)
        nl = sim.model.neighbors
        assert (nl.grid, nl.cell_split) == (grid, split)
        assert (nl._cells is not None) == (grid == "cells")
