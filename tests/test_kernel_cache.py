"""armtrack.kernel_cache: a kernel's cache follows the code it inlines from another module."""

import subprocess
import sys
import textwrap


def _run(root) -> str:
    return subprocess.run([sys.executable, "-c", "import pkg.kern; print(pkg.kern.f())"], cwd=root,
                          capture_output=True, text=True, check=True).stdout.strip()


def _helper(root, value: int) -> None:
    (root / "pkg" / "helpers.py").write_text(textwrap.dedent(f"""
        from numba import njit

        STEP = {value}


        @njit(cache=True, inline="always")
        def step():
            return STEP
        """))


def test_a_change_in_an_inlined_module_recompiles_the_kernel(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "kern.py").write_text(textwrap.dedent("""
        from numba import njit

        from pkg.helpers import step
        from armtrack.kernel_cache import refresh


        @njit(cache=True)
        def f():
            return step() * 10


        refresh(globals())
        """))
    _helper(tmp_path, 1)
    assert _run(tmp_path) == "10"
    assert list((tmp_path / "pkg" / "__pycache__").glob("kern.f-*.nbi"))  # cached
    assert _run(tmp_path) == "10"  # from the cache
    _helper(tmp_path, 2)  # kern.py unchanged: numba alone would load the kernel cached with STEP 1
    assert _run(tmp_path) == "20"
    assert _run(tmp_path) == "20"


def test_dependencies_are_the_packages_modules_referred_to():
    from armtrack.fusion import kernel
    from armtrack.kernel_cache import dependencies

    assert dependencies(vars(kernel)) == ["armtrack.fusion.ekf_steps"]


def test_a_module_still_importing_leaves_the_cache_to_numba(monkeypatch, tmp_path):
    """Mid-cycle, a dependency's names are not all there yet: no digest (it would flip with the
    order of the imports, and drop the cache at every other start)."""
    import importlib.machinery
    import types

    from armtrack.kernel_cache import dependencies

    half = types.ModuleType("armtrack.half_imported")
    half.__file__ = str(tmp_path / "half_imported.py")
    half.__spec__ = importlib.machinery.ModuleSpec("armtrack.half_imported", None)
    half.__spec__._initializing = True
    monkeypatch.setitem(sys.modules, "armtrack.half_imported", half)
    assert dependencies({"__name__": "armtrack.fusion.some_kernels", "half": half}) is None
    half.__spec__._initializing = False
    assert dependencies({"__name__": "armtrack.fusion.some_kernels", "half": half}) == ["armtrack.half_imported"]
