"""Writing an FMU: :func:`export_fmu` (the problem, its schedule, its plugins and the
slave script packaged by pythonfmu), :func:`is_fmu` and :func:`default_experiment`.
:mod:`frictionstage.fmu` re-exports every name here.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Any

from frictionstage.fmumodel import (
    StageFmu,
    _version,
)
from frictionstage.fmuvariables import (
    FMU_FORMAT,
    MANIFEST_FILE,
    PROBLEM_FILE,
    SCHEDULE_FILE,
    SLAVE_CLASS,
    SLAVE_MODULE,
    FmuError,
    _checked,
)
from frictionstage.params import ParameterError
from frictionstage.problem import Problem

__all__ = ["export_fmu", "is_fmu", "PLUGIN_FOLDER"]

# ---------------------------------------------------------------------- export
_SLAVE_SCRIPT = '''\
"""The frictionstage stage as an FMI 2.0 co-simulation FMU (written by
frictionstage.fmu.export_fmu; the exported problem is problem.toml beside this file).

This runs in the Python interpreter of the process that loads the FMU's binary; that Python
needs frictionstage and its dependencies importable (see frictionstage's docs/fmu.md).
"""

from pythonfmu import Fmi2Slave

try:
    from frictionstage.fmu import attach
except ImportError as exc:
    import sys

    raise ImportError(
        "this FMU needs the frictionstage package in the Python that runs it "
        f"(Python {{sys.version.split()[0]}}, prefix {{sys.prefix}}, path {{sys.path}}): "
        "install frictionstage there (pip install 'frictionstage[fmu]'), or put the folder "
        "that holds it and its dependencies on PYTHONPATH"
    ) from exc


class {cls}(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._binding = attach(self)

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._binding.setup_experiment(start_time)

    def exit_initialization_mode(self):
        self._binding.exit_initialization_mode()

    def do_step(self, current_time, step_size):
        return self._binding.do_step(current_time, step_size)

    def to_xml(self, model_options=None):
        return self._binding.to_xml(super().to_xml(model_options or {{}}))

    def _get_fmu_state(self):
        return self._binding.get_state()

    def _set_fmu_state(self, state):
        self._binding.set_state(state)
'''


def is_fmu(path: str | Path) -> bool:
    """Whether ``path`` is a file that looks like an FMU (a zip archive with a
    ``modelDescription.xml``)."""
    path = Path(path)
    if not path.is_file():
        return False
    try:
        with zipfile.ZipFile(path) as archive:
            return "modelDescription.xml" in archive.namelist()
    except (zipfile.BadZipFile, OSError):
        return False


def export_fmu(
    problem: Problem, path: str | Path, *, overwrite: bool = False, schedule: Any = None
) -> Path:
    """Write an FMI 2.0 co-simulation FMU of ``problem`` to ``path``.

    Parameters
    ----------
    problem : Problem
        The stage, an elliptical drive (its directions and amplitudes become the inputs'
        start values), the model and solver options.  The number of actuators is fixed in
        the FMU; the stage parameters, the drive's frequency, ellipse ratio and phase and the
        tolerance are FMU parameters with the problem's values as start values.
    path : str or Path
        The FMU file to write, ending in ``.fmu``.  It appears only when complete (written
        under a temporary name beside it, then renamed).  An existing FMU there is
        replaced; any other existing file only with ``overwrite``.
    overwrite : bool
        Replace an existing file that is not an FMU.
    schedule : DriveSchedule, optional
        A drive schedule the FMU follows in its default experiment (see :class:`StageFmu`;
        the parameter ``follow_schedule`` set to 0 hands the drive to the inputs).

    Returns
    -------
    Path
        The FMU written.

    Raises
    ------
    ParameterError
        For a path that does not end in ``.fmu``, is a folder, or is a file other than an
        FMU (without ``overwrite``).
    ImportError
        If pythonfmu is not installed (``pip install 'frictionstage[fmu]'``).
    """
    _checked(problem)
    if schedule is not None:
        StageFmu(problem, schedule=schedule)  # a schedule the FMU cannot run: named now
    target = Path(path)
    if target.suffix.lower() != ".fmu":
        raise ParameterError(f"--out {str(target)!r}: an FMU's file name ends in .fmu")
    if target.is_dir():
        raise ParameterError(f"--out {str(target)!r}: is a folder; give the FMU's file name")
    if target.exists() and not overwrite and not is_fmu(target):
        raise ParameterError(
            f"--out {str(target)!r}: exists and is not an FMU; refusing to replace it "
            "(use --overwrite / overwrite=True)"
        )
    try:
        from pythonfmu.builder import FmuBuilder
    except ImportError:
        raise ImportError(
            "exporting an FMU needs pythonfmu: pip install 'frictionstage[fmu]'"
        ) from None
    parent = target.parent if str(target.parent) else Path(".")
    label = f"--out {str(target)!r}"
    blocked = next((a for a in (parent, *parent.parents) if a.exists() and not a.is_dir()), None)
    if blocked is not None:
        raise ParameterError(f"{label}: {str(blocked)!r} is not a folder")
    try:
        parent.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=parent))
    except OSError as exc:
        raise ParameterError(f"{label}: cannot write there ({exc.strerror})") from None
    try:
        source = work / "source"
        source.mkdir()
        script = source / f"{SLAVE_MODULE}.py"
        script.write_text(_SLAVE_SCRIPT.format(cls=SLAVE_CLASS), encoding="utf-8")
        bundled = _bundle_plugins(problem, source)
        problem.replace(plugins=()).to_toml(source / PROBLEM_FILE)
        if problem.plugins:
            _name_plugins(source / PROBLEM_FILE, bundled)
        manifest = {
            "tool": "frictionstage",
            "frictionstage_version": _version(),
            "format": FMU_FORMAT,
            "n_actuators": problem.n_actuators,
        }
        (source / MANIFEST_FILE).write_text(json.dumps(manifest, indent=2) + "\n", "utf-8")
        if schedule is not None:
            import tomli_w

            text = tomli_w.dumps({"schedule": schedule.to_list()})
            (source / SCHEDULE_FILE).write_text(text, encoding="utf-8")
        built = work / target.name
        with _builder_isolated():
            FmuBuilder.build_FMU(
                script,
                dest=built,
                project_files=[
                    source / PROBLEM_FILE,
                    source / MANIFEST_FILE,
                    *([source / SCHEDULE_FILE] if schedule is not None else []),
                    *([source / PLUGIN_FOLDER] if (source / PLUGIN_FOLDER).is_dir() else []),
                    # a sampled drive's samples, beside the problem file that names them
                    *[f for f in source.glob("*.csv")],
                ],
                canGetAndSetFMUstate=True,
            )
        if not is_fmu(built):  # pragma: no cover - pythonfmu's own failure
            raise FmuError(f"pythonfmu did not write an FMU at {built}")
        os.replace(built, target)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return target


#: Folder of the bundled plugin files in the FMU's resources.
PLUGIN_FOLDER = "plugins"


def _bundle_plugins(problem: Problem, source: Path) -> list[str]:
    """Copy the problem's plugin files into ``source/plugins``; returns the plugins as the
    FMU's problem file names them (files relative to it, modules by name)."""
    out = []
    for spec in problem.plugins:
        path = Path(spec)
        if path.is_absolute():
            folder = source / PLUGIN_FOLDER
            folder.mkdir(exist_ok=True)
            if path.name == "__init__.py":
                shutil.copytree(path.parent, folder / path.parent.name)
                out.append(f"{PLUGIN_FOLDER}/{path.parent.name}/__init__.py")
            else:
                shutil.copy2(path, folder / path.name)
                out.append(f"{PLUGIN_FOLDER}/{path.name}")
        else:
            out.append(spec)
    return out


def _name_plugins(path: Path, plugins: list[str]) -> None:
    """Put ``plugins = [...]`` at the top of a problem file."""
    import tomli_w

    line = tomli_w.dumps({"plugins": plugins})
    path.write_text(line + path.read_text(encoding="utf-8"), encoding="utf-8")


@contextlib.contextmanager
def _builder_isolated():
    """pythonfmu's builder imports the slave script by name and puts its folder on
    ``sys.path`` for good; undo both so the exporting process is left as it was."""
    saved_path = list(sys.path)
    had_module = SLAVE_MODULE in sys.modules
    try:
        yield
    finally:
        sys.path[:] = saved_path
        if not had_module:
            sys.modules.pop(SLAVE_MODULE, None)
