"""Moving AI benchmark maps: parsing, terrain, octile costs, every bundled problem."""

import heapq
import math

import numpy as np
import pytest

import mfpt_jax as mj
from mfpt_jax.envs import movingai

MAP = movingai.bundled("arena.map")
SCEN = movingai.bundled("arena.map.scen")


def map_rows(path):
    """The map's rows as strings, read by hand: the 4 header lines, then rows."""
    with open(path) as f:
        lines = f.read().split("\n")
    assert lines[0] == "type octile" and lines[3] == "map"
    H, W = int(lines[1].split()[1]), int(lines[2].split()[1])
    rows = lines[4 : 4 + H]
    assert all(len(r) == W for r in rows)
    return rows


def scen_lines(path):
    with open(path) as f:
        return [ln.split("\t") for ln in f.read().split("\n")[1:] if ln]


def dijkstra(rows, start, goal):
    """Octile shortest path length, no corner cutting, plain heapq Dijkstra."""
    H, W = len(rows), len(rows[0])

    def ok(r, c):
        return 0 <= r < H and 0 <= c < W and rows[r][c] in ".GS"

    dist, heap = {start: 0.0}, [(0.0, start)]
    while heap:
        d, (r, c) = heapq.heappop(heap)
        if (r, c) == goal:
            return d
        if d > dist[(r, c)]:
            continue
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if (dr, dc) == (0, 0) or not ok(r + dr, c + dc):
                    continue
                if dr and dc and not (ok(r + dr, c) and ok(r, c + dc)):
                    continue
                nd = d + (math.sqrt(2.0) if dr and dc else 1.0)
                if nd < dist.get((r + dr, c + dc), math.inf):
                    dist[(r + dr, c + dc)] = nd
                    heapq.heappush(heap, (nd, (r + dr, c + dc)))
    return math.inf


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_the_bundled_map_has_as_many_states_as_passable_characters():
    rows = map_rows(MAP)
    env = mj.GridWorld.from_movingai(MAP, SCEN, 0)
    assert env.shape == (len(rows), len(rows[0]))
    assert env.num_states == sum(ch in ".GS" for row in rows for ch in row)
    chars = np.array([list(r) for r in rows])
    np.testing.assert_array_equal(env.free, np.isin(chars, list(".GS")))


def test_scenarios_read_x_as_the_column_and_y_as_the_row():
    problems = movingai.read_scen(SCEN)
    lines = scen_lines(SCEN)
    assert len(problems) == len(lines)
    for p, f in zip(problems, lines, strict=True):
        assert p.bucket == int(f[0]) and p.map == f[1]
        assert (p.width, p.height) == (int(f[2]), int(f[3]))
        assert p.start == (int(f[5]), int(f[4])) and p.goal == (int(f[7]), int(f[6]))
        assert p.optimal_length == float(f[8])


def test_every_bundled_problem_has_minus_its_optimal_length_as_start_value():
    rows = map_rows(MAP)
    lines = scen_lines(SCEN)
    for i, p in enumerate(movingai.read_scen(SCEN)):
        env = mj.GridWorld.from_movingai(MAP, SCEN, scenario=i)
        assert env.cell_of(env.start) == p.start and env.cell_of(env.goal) == p.goal
        sol = mj.value_iteration(env.to_mdp(gamma=1.0, dtype=np.float64), tol=1e-10)
        assert bool(sol.converged)
        length = -float(sol.values[env.start])
        oracle = dijkstra(rows, p.start, p.goal)
        assert abs(length - oracle) <= 1e-9 * max(1.0, oracle), i
        # the file prints 6 significant digits: agree to half its last digit
        decimals = len(lines[i][8].partition(".")[2])
        assert abs(length - p.optimal_length) <= 0.5 * 10.0**-decimals + 1e-12, i


def test_terrain_characters_follow_the_octile_benchmark_rules(tmp_path):
    path = write(tmp_path, "t.map", "type octile\nheight 2\nwidth 4\nmap\n.GS@\nOTW.\n")
    np.testing.assert_array_equal(
        movingai.read_map(path),
        [[True, True, True, False], [False, False, False, True]],
    )


def test_benchmark_worlds_move_eight_ways_without_corner_cutting(tmp_path):
    # (0, 0) -> (1, 1) diagonally passes the tree at (0, 1): blocked, so around
    path = write(
        tmp_path, "c.map", "type octile\nheight 3\nwidth 3\nmap\n.T.\n...\n...\n"
    )
    env = movingai.load(path, start=(0, 0), goal=(1, 1))
    assert env.action_names == ("N", "NE", "E", "SE", "S", "SW", "W", "NW")
    np.testing.assert_allclose(env.step_rewards, [-1, -(2**0.5)] * 4, rtol=1e-15)
    assert env.cell_of(env.successors()[env.start, 3]) == (0, 0)  # SE stays
    sol = mj.value_iteration(env.to_mdp(gamma=1.0), tol=1e-12)
    assert float(sol.values[env.start]) == pytest.approx(-2.0, abs=1e-12)
    assert dijkstra(map_rows(path), (0, 0), (1, 1)) == 2.0


ISLAND = "type octile\nheight 4\nwidth 6\nmap\n..T...\n..T.T.\n..TTT.\nT.T..T\n"


def test_unreachable_cells_stay_states_unless_dropped(tmp_path):
    path = write(tmp_path, "i.map", ISLAND)
    rows = map_rows(path)
    env = movingai.load(path, start=(0, 0), goal=(3, 1))
    assert env.num_states == sum(ch == "." for r in rows for ch in r)
    # at gamma 1 the island never settles, the goal-reaching values are exact
    sol = mj.value_iteration(env.to_mdp(gamma=1.0), tol=1e-9, max_sweeps=300)
    assert not bool(sol.converged)
    for s, cell in enumerate(map(tuple, env.cells)):
        d = dijkstra(rows, cell, (3, 1))
        if d < math.inf:
            assert float(sol.values[s]) == pytest.approx(-d, abs=1e-12)
        else:
            assert float(sol.values[s]) <= -300
    kept = movingai.load(path, start=(0, 0), goal=(3, 1), drop_unreachable=True)
    reach = [c for c in map(tuple, env.cells) if dijkstra(rows, c, (3, 1)) < 1e9]
    assert [tuple(c) for c in kept.cells] == reach
    assert bool(mj.value_iteration(kept.to_mdp(gamma=1.0), tol=1e-9).converged)


def test_a_goal_out_of_reach_of_the_start_is_refused(tmp_path):
    path = write(tmp_path, "i.map", ISLAND)
    with pytest.raises(ValueError, match="cannot be reached from the start"):
        movingai.load(path, start=(0, 0), goal=(0, 5))


@pytest.mark.parametrize(
    "text,match",
    [
        ("type tile\nheight 1\nwidth 2\nmap\n..\n", "type octile"),
        ("type octile\nheight 2\nwidth 2\nmap\n..\n", "says 2 rows, found 1"),
        ("type octile\nheight 1\nwidth 2\nmap\n.x\n", r"row 0 .* with \['x'\]"),
        ("type octile\nheight 1\nwidth 3\nmap\n..\n", "row 0 must have 3"),
        ("type octile\nheight one\nwidth 2\nmap\n..\n", "must be ints"),
        ("hello\n", "bad header line 1"),
    ],
)
def test_malformed_maps_are_refused(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        movingai.read_map(write(tmp_path, "bad.map", text))


def test_bad_problems_are_refused(tmp_path):
    with pytest.raises(ValueError, match=r"scenario must lie in \[0, 160\)"):
        movingai.load(MAP, SCEN, scenario=160)
    with pytest.raises(TypeError, match="scenario must be an int"):
        movingai.load(MAP, SCEN, scenario=1.0)
    with pytest.raises(ValueError, match="give scen_path, or both"):
        movingai.load(MAP)
    with pytest.raises(ValueError, match="give one or other"):
        movingai.load(MAP, SCEN, start=(1, 1))
    with pytest.raises(ValueError, match="start .* is not a passable cell"):
        movingai.load(MAP, start=(0, 0), goal=(3, 3))
    small = write(tmp_path, "s.map", "type octile\nheight 2\nwidth 2\nmap\n..\n..\n")
    with pytest.raises(ValueError, match="for a 49 x 49 map"):
        movingai.load(small, SCEN, 0)
    scen = write(tmp_path, "b.scen", "version 1\n0\tx.map\t2\t2\t0\t0\t1\n")
    with pytest.raises(ValueError, match="line 2 must have 9 fields"):
        movingai.read_scen(scen)
    with pytest.raises(ValueError, match="begin with 'version 1'"):
        movingai.read_scen(write(tmp_path, "c.scen", "0\tx.map\n"))
    with pytest.raises(ValueError, match="no bundled Moving AI file"):
        movingai.bundled("../grid.py")
