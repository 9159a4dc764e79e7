"""The ground-floor helpers: atomic writes, tables, progress bars that suit logs."""

import io
import json
import os

import pytest

from moca_jax import util


def test_writes_are_atomic_and_leave_no_temporary_file(tmp_path):
    p = util.write_json(tmp_path / "a" / "x.json", {"b": 1, "a": [1, 2]}, indent=1)
    assert p.read_text() == json.dumps({"b": 1, "a": [1, 2]}, indent=1, sort_keys=True) + "\n"
    util.write_json(p, {"é": 1}, indent=None, sort_keys=False, ensure_ascii=False)
    assert p.read_text(encoding="utf-8") == '{"é": 1}\n'
    util.write_text(tmp_path / "t.txt", "hello")
    assert (tmp_path / "t.txt").read_text() == "hello"
    util.copy_file(tmp_path / "t.txt", tmp_path / "u.txt")
    assert (tmp_path / "u.txt").read_text() == "hello"
    assert sorted(f.name for f in tmp_path.rglob("*") if ".tmp" in f.name) == []


def test_a_failed_write_keeps_the_old_file_and_removes_the_temporary_one(tmp_path):
    p = util.write_text(tmp_path / "x.txt", "old")
    with pytest.raises(TypeError):
        util.write_json(p, {"x": object()})
    with pytest.raises(RuntimeError):
        with util.atomic_path(p, suffix=".npz") as tmp:
            assert tmp.name.endswith(".npz") and tmp.parent == p.parent
            tmp.write_text("half")
            raise RuntimeError("crash")
    assert p.read_text() == "old" and [f.name for f in tmp_path.iterdir()] == ["x.txt"]


def test_format_table_columns_in_first_seen_order_and_numbers():
    text = util.format_table([{"a": 1234, "b": 0.5}, {"c": None, "a": 2.0e-5}, {"b": 12345.6}])
    lines = text.splitlines()
    assert [c.strip() for c in lines[0].strip("|").split("|")] == ["a", "b", "c"]
    assert set(lines[1]) <= {"|", "-"}
    assert [c.strip() for c in lines[2].strip("|").split("|")] == ["1,234", "0.50", ""]
    assert [c.strip() for c in lines[3].strip("|").split("|")] == ["2e-05", "", "-"]
    assert [c.strip() for c in lines[4].strip("|").split("|")] == ["", "12,346", ""]
    assert util.format_table([]) == "(no rows)"


def test_progress_bar_writes_plain_lines_where_no_terminal_is(monkeypatch):
    monkeypatch.setattr(util, "LOG_INTERVAL_S", 3600.0)
    out = io.StringIO()
    for _ in util.progress_bar(range(1000), desc="work", file=out):
        pass
    bar = util.progress_bar(total=4, desc="quiet", leave=False, file=out)
    for k in range(4):
        bar.update(1)
        bar.set_postfix(loss=k)  # a refresh tqdm forces: still rate-limited
    bar.close()
    lines = out.getvalue().split("\n")
    assert "\r" not in out.getvalue() and lines[-1] == ""
    assert len(lines) == 4, lines  # work: start and end; quiet: start only (it does not stay)
    assert lines[0].startswith("work:   0%") and "1000/1000" in lines[1] and lines[2].startswith("quiet")


def test_progress_bar_is_live_in_a_terminal():
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    out = Terminal()
    bar = util.progress_bar(total=2, desc="live", file=out, mininterval=0)
    bar.update(2)
    bar.close()
    assert type(bar) is util.tqdm and "\r" in out.getvalue()


def test_huge_pages_are_wanted_only_where_they_can_be_had(tmp_path):
    thp = tmp_path / "enabled"
    thp.write_text("always [madvise] never\n")
    import platform
    import sys

    on_glibc = sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"
    assert util.huge_pages_wanted({}, thp) is on_glibc
    assert not util.huge_pages_wanted({"MOCA_JAX_HUGE_PAGES": "0"}, thp)
    assert not util.huge_pages_wanted({"GLIBC_TUNABLES": "glibc.malloc.hugetlb=1"}, thp)  # restarted already
    thp.write_text("always madvise [never]\n")
    assert not util.huge_pages_wanted({}, thp)
    assert not util.huge_pages_wanted({}, tmp_path / "missing")


def test_the_restart_keeps_the_command_line_and_other_tunables():
    import subprocess
    import sys

    if not util.huge_pages_wanted({}):
        pytest.skip("no glibc with transparent huge pages here")
    code = ("import os, sys; from moca_jax.util import reexec_with_huge_pages; reexec_with_huge_pages(); "
            "print(os.environ['GLIBC_TUNABLES'], sys.argv[1:])")
    env = {k: v for k, v in os.environ.items() if k != util.HUGE_PAGES_ENV}
    env["GLIBC_TUNABLES"] = "glibc.malloc.arena_max=2"
    out = subprocess.run([sys.executable, "-c", code, "a", "--b"], env=env, capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1 ['a', '--b']"
