"""numba's cache follows every source file (firmware_iface.jit_cache): a kernel that calls a
kernel of another file runs the new code after that file changes, where numba alone keeps
loading the old machine code."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

from firmware_iface import jit_cache

REPO = Path(__file__).resolve().parents[2]
MODULE = REPO / "firmware_iface" / "jit_cache.py"


def _package(root: Path, k: int) -> Path:
    pkg = root / "kpkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text(textwrap.dedent(f"""
        from numba import njit
        K = {k}
        @njit(cache=True)
        def f():
            return K
    """))
    (pkg / "b.py").write_text(textwrap.dedent("""
        from numba import njit
        from kpkg.a import f
        @njit(cache=True)
        def g():
            return 10 * f()
    """))
    return pkg


def _run(root: Path, configure: bool) -> int:
    """g() in a fresh interpreter, with or without jit_cache.configure on the package."""
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(root)!r})
        from pathlib import Path
        if {configure!r}:  # the module alone (the package's import would key it on itself)
            import importlib.util
            spec = importlib.util.spec_from_file_location("jc", {str(MODULE)!r})
            jc = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(jc)
            assert jc.configure([Path({str(root / "kpkg")!r})], Path({str(root)!r}))
        from kpkg.b import g
        print(g())
    """)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=120, check=True)  # fmt: skip
    return int(out.stdout.strip().splitlines()[-1])


def _edit(pkg: Path, k: int) -> None:
    a = pkg / "a.py"
    st = a.stat()
    a.write_text(a.read_text().replace("K = 1", f"K = {k}"))
    os.utime(a, ns=(st.st_atime_ns, st.st_mtime_ns + 2_000_000_000))  # a later stamp, surely


def test_numba_alone_keeps_the_old_callee_and_the_configured_cache_does_not(
    tmp_path: Path,
) -> None:
    alone, ours = tmp_path / "alone", tmp_path / "ours"
    for d in (alone, ours):
        d.mkdir()
    pa, po = _package(alone, 1), _package(ours, 1)
    assert _run(alone, False) == 10 and _run(ours, True) == 10
    assert _run(alone, False) == 10 and _run(ours, True) == 10  # now from the caches
    _edit(pa, 2)
    _edit(po, 2)
    # the hazard: numba checks g's cache against b.py only (if this ever gives 20, numba
    # tracks a kernel's callees itself and jit_cache is no longer needed)
    assert _run(alone, False) == 10
    assert _run(ours, True) == 20


def test_the_digest_follows_a_file_and_nothing_else(tmp_path: Path) -> None:
    pkg = _package(tmp_path, 1)
    d1 = jit_cache.source_digest([pkg])
    (pkg / "__pycache__").mkdir()
    (pkg / "__pycache__" / "x.py").write_text("not a source")
    (pkg / "notes.txt").write_text("not python")
    assert jit_cache.source_digest([pkg]) == d1
    _edit(pkg, 3)
    assert jit_cache.source_digest([pkg]) != d1


def _configure_in_child(env: dict[str, str]) -> str:
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(REPO)!r})
        from pathlib import Path
        from firmware_iface import jit_cache  # the package's own call ran on import
        import os
        print(os.environ.get("NUMBA_CACHE_DIR", "<unset>"))
        print("numba" in sys.modules)
    """)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=60, check=True)  # fmt: skip
    return out.stdout


def test_the_packages_set_it_on_import_under_the_user_cache(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    out = _configure_in_child(env).splitlines()
    cache = Path(out[0])
    assert cache.parent == tmp_path / "ariana-rov" / "numba" and cache.is_dir()
    assert len(cache.name) == 16
    assert out[1] == "False"  # set before numba was imported


def test_a_numba_cache_dir_in_the_environment_holds_the_digest_directories(
    tmp_path: Path,
) -> None:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "unit"), XDG_CACHE_HOME=str(tmp_path))
    first = Path(_configure_in_child(env).splitlines()[0])
    assert first.parent == tmp_path / "unit" and len(first.name) == 16
    assert not (tmp_path / "ariana-rov").exists()
    # a child of a configured process, on the same sources: the same directory, not nested
    env["NUMBA_CACHE_DIR"] = str(first)
    assert Path(_configure_in_child(env).splitlines()[0]) == first


def test_a_child_on_other_sources_puts_its_cache_beside_its_parents(tmp_path: Path) -> None:
    inherited = tmp_path / "unit" / "0123456789abcdef"  # a digest of other sources
    inherited.mkdir(parents=True)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(inherited), XDG_CACHE_HOME=str(tmp_path))
    got = Path(_configure_in_child(env).splitlines()[0])
    assert got.parent == tmp_path / "unit" and got != inherited


def test_numba_imported_first_is_warned_about(tmp_path: Path) -> None:
    code = textwrap.dedent(f"""
        import sys, logging
        logging.basicConfig(level=logging.WARNING)
        sys.path.insert(0, {str(REPO)!r})
        import numba
        import firmware_iface
        import os
        print(os.environ.get("NUMBA_CACHE_DIR", "<unset>"))
    """)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=60, check=True)  # fmt: skip
    assert out.stdout.strip() == "<unset>"
    assert "numba was imported before the control packages" in out.stderr


def test_no_writable_place_leaves_numbas_default(tmp_path: Path) -> None:
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache directory would go")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(blocked)
    assert _configure_in_child(env).splitlines()[0] == "<unset>"


def test_old_source_states_are_pruned_after_a_week_and_young_ones_kept(tmp_path: Path) -> None:
    pkg = _package(tmp_path, 1)
    parent = tmp_path / "c" / "ariana-rov" / "numba"
    old, young = parent / "0000000000000000", parent / "1111111111111111"
    for d in (old, young):
        d.mkdir(parents=True)
        (d / "k.nbi").write_text("")
    week = jit_cache.KEEP_DAYS * 86400.0
    t = old.stat().st_mtime - week - 60.0
    os.utime(old, (t, t))
    other = parent / "not-ours"  # anything else in a shared cache is never touched
    other.mkdir()
    os.utime(other, (t, t))
    env_before = os.environ.pop("NUMBA_CACHE_DIR", None)
    try:
        sys_numba = sys.modules.pop("numba", None)  # (configure only looks it up)
        try:
            got = jit_cache.configure([pkg], tmp_path / "c")
        finally:
            if sys_numba is not None:
                sys.modules["numba"] = sys_numba
    finally:
        os.environ.pop("NUMBA_CACHE_DIR", None)
        if env_before is not None:
            os.environ["NUMBA_CACHE_DIR"] = env_before
    assert got is not None and Path(got).parent == parent
    assert not old.exists() and young.exists() and other.exists() and Path(got).is_dir()
