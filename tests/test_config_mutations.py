"""Malformed site and team files, generated from the shipped ones (issue 9, "Hostile input").

DESIGN sec. 5: every configuration error is found before anything starts and named with the
file, the key or feature, and the value. Here each of ~240 mutations of the shipped
``configs/sydney-heads`` and ``configs/harbour-breakwater`` (deleted keys and tables, wrong
types, NaN and infinities, zero, negative, huge and tiny values, integers beyond any float,
out-of-range and duplicated ids, unknown keys, bad strings, swapped longitude/latitude, open or
crossing rings, S off R's boundary, duplicated features, truncated TOML and JSON, binary
garbage, nesting 100,000 deep) must make ``usv-intercept site show`` exit 2 with ONE line on
stderr that names a file of the site, and never raise (a traceback). Random byte flips of both
files may or may not leave a valid file: they must end in exit 0 or in exit 2 with one line.
Everything runs in-process through ``lab.cli.main``.
"""

import pathlib
import random
import shutil

import pytest

from mav_bridge.config import load_team
from sitl_mock.teamfile import load_mock
from mav_bridge.errors import ConfigError
from lab.mutations import (CONFIGS, SITES, cases, mutated_team_texts, run_config_mutations,
                                  site_show, write_case)

CASES = cases()


def test_there_are_at_least_100_mutations_of_each_kind_overall():
    team = [c for c in CASES if c[1].startswith("team:")]
    geo = [c for c in CASES if c[1].startswith("geojson:")]
    assert len(CASES) >= 200 and len(team) >= 100 and len(geo) >= 50
    assert len({(s, n.split(":")[0], t) for s, n, t in CASES}) == len(CASES)   # each one a different file


def _site_with(tmp_path: pathlib.Path, site: str, name: str, text: str) -> pathlib.Path:
    folder = tmp_path / site
    shutil.copytree(CONFIGS / site, folder)
    write_case(folder / ("team.toml" if name.startswith("team:") else "site.geojson"), text)
    return folder


@pytest.mark.parametrize("site,name,text", CASES, ids=[f"{s}/{n}" for s, n, _ in CASES])
def test_malformed_file_is_rejected_with_one_line(tmp_path, site, name, text):
    folder = _site_with(tmp_path, site, name, text)
    rc, err = site_show(folder)          # any exception here is the failure: a traceback for the user
    lines = err.strip().splitlines()
    assert rc == 2, f"accepted: {name}"
    assert len(lines) == 1, err
    assert lines[0].startswith("usv-intercept site: error: ") and str(folder) in lines[0], lines[0]


@pytest.mark.parametrize("site", SITES)
def test_team_mutations_raise_config_error_from_load_team(tmp_path, site):
    """The library path the mock uses (the daemon's is load_team alone, which leaves the [mock] table to
    the world): ConfigError (one line), nothing else."""
    n = 0
    for name, text in mutated_team_texts(site).items():
        folder = tmp_path / f"{site}-{n}"
        shutil.copytree(CONFIGS / site, folder)
        write_case(folder / "team.toml", text)
        with pytest.raises(ConfigError) as e:
            load_mock(load_team(folder))
        assert "\n" not in str(e.value), (name, str(e.value))
        n += 1
    assert n >= 90


@pytest.mark.parametrize("site", SITES)
@pytest.mark.parametrize("which", ["team.toml", "site.geojson"])
def test_random_byte_flips_never_crash(tmp_path, site, which):
    """Flipping 1-8 random bytes may leave a valid file (a digit of a comment): exit 0 or exit 2 with
    one line, never a traceback. Seeded."""
    rng = random.Random(f"{site}/{which}")
    raw = (CONFIGS / site / which).read_bytes()
    outcomes = {0: 0, 2: 0}
    for i in range(30):
        data = bytearray(raw)
        for _ in range(rng.randrange(1, 9)):
            data[rng.randrange(len(data))] = rng.randrange(256)
        folder = tmp_path / f"flip{i}"
        shutil.copytree(CONFIGS / site, folder)
        (folder / which).write_bytes(bytes(data))
        rc, err = site_show(folder)
        assert rc in (0, 2), (rc, err)
        if rc == 2:
            assert len(err.strip().splitlines()) == 1, err
        outcomes[rc] += 1
    print(site, which, outcomes)
    assert outcomes[2] > 0


def test_campaign_summary_counts_every_case_as_rejected():
    """The fault campaign's report of the same mutations: all rejected with one line, none crashed."""
    r = run_config_mutations()
    print(r)
    assert r["total"] == len(CASES) and r["rejected"] == r["total"], r["failures"]
    assert r["crashed"] == 0
