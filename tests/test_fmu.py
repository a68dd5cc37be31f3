"""The FMU: its variables and doStep logic (no FMU needed), and the exported FMU run by fmpy
against ``simulate``, a Stepper driven the same way and the independent SciPy reference.

fmpy loads the FMU's binary into this process, so the FMU runs in this interpreter and
imports this frictionstage.  Tests that export or run an FMU are skipped only when pythonfmu
or fmpy is missing (the ``test`` extra installs both).
"""

import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from frictionstage import (
    DCDrive,
    EllipticalDrive,
    ParameterError,
    Problem,
    StageParameters,
    Stepper,
    simulate,
)
from frictionstage.fmu import (
    FmuError,
    StageFmu,
    export_fmu,
    fmu_variables,
    is_fmu,
    python_environment,
)
from reference import reference_run

HERE = Path(__file__).parent
CASES = {"linear": (60.0, 60.0, 60.0), "combined": (75.0, 135.0, 15.0)}
DURATION = 3e-3
POSE_VELOCITY = ("x_m", "y_m", "theta_rad", "vx_m_s", "vy_m_s", "omega_rad_s")


def thesis_problem(directions=(0.0, 0.0, 0.0), **values):
    problem = Problem.from_preset("thesis").replace(drive=EllipticalDrive(directions))
    return problem.with_values(values) if values else problem


def scales(params, pose_velocity):
    """Per-output scale of a run: the largest translation (rotation at the actuator radius)
    and likewise for the velocities, so that components that stay at rounding level (the
    linear case's rotation) are judged against the motion of the run."""
    ra = params.actuator_radius
    pv = np.asarray(pose_velocity)
    span = max(np.abs(pv[:, 0:2]).max(), ra * np.abs(pv[:, 2]).max())
    vspan = max(np.abs(pv[:, 3:5]).max(), ra * np.abs(pv[:, 5]).max())
    return np.array([span, span, span / ra, vspan, vspan, vspan / ra])


def simulated(problem, duration, interval):
    ds = simulate(
        problem.replace(solver=problem.solver.replace(sample_interval=interval)), duration
    )
    return ds.time.values, np.column_stack([ds[name].values for name in POSE_VELOCITY])


# ---------------------------------------------------------------------- variables
def test_variables_of_the_thesis_problem():
    problem = thesis_problem((75, 135, 15))
    variables = {v.name: v for v in fmu_variables(problem)}
    inputs = [v.name for v in variables.values() if v.causality == "input"]
    outputs = [v.name for v in variables.values() if v.causality == "output"]
    assert inputs == [f"direction_deg_{j}" for j in (1, 2, 3)] + [
        f"amplitude_V_{j}" for j in (1, 2, 3)
    ]
    assert outputs == [
        *POSE_VELOCITY,
        "contact_force_1_N",
        "contact_force_2_N",
        "contact_force_3_N",
    ]
    assert [variables[f"direction_deg_{j}"].start for j in (1, 2, 3)] == [75.0, 135.0, 15.0]
    assert variables["amplitude_V_2"].start == 150.0
    # every stage parameter, under its name; list fields item by item
    params = problem.parameters
    for name in StageParameters.field_names():
        value = getattr(params, name)
        if value is None:
            assert not any(v.startswith(name) for v in variables)
        elif isinstance(value, tuple):
            assert [variables[f"{name}_{k + 1}"].start for k in range(len(value))] == list(value)
        else:
            assert variables[name].start == value
            assert variables[name].causality == "parameter"
    assert variables["gap"].unit == "m" and "delta" in variables["gap"].description
    assert variables["stage_inertia"].fmi_unit == "kg.m2"
    assert variables["frequency"].start == 1e3
    assert variables["ellipse_ratio"].start == 2.0
    assert variables["phase_deg"].start == 0.0
    assert variables["rtol"].start == problem.solver.rtol
    assert variables["n_actuators"].start == 3 and variables["n_actuators"].kind == "integer"


def test_variables_follow_the_number_of_actuators_and_per_actuator_drive():
    params = StageParameters(actuator_angles_deg=(0, 90, 180, 270), actuator_radii=(0.08,) * 4)
    drive = EllipticalDrive(
        (0, 90, 180, 270), amplitude=(100, 110, 120, 130), frequency=1e3, phase_deg=(0, 90, 0, 90)
    )
    names = [v.name for v in fmu_variables(Problem(parameters=params, drive=drive))]
    for j in range(1, 5):
        for stem in (
            "direction_deg_",
            "amplitude_V_",
            "actuator_angles_deg_",
            "actuator_radii_",
            "phase_deg_",
        ):
            assert f"{stem}{j}" in names
        assert f"contact_force_{j}_N" in names
    assert "contact_force_5_N" not in names
    assert "phase_deg" not in names and "frequency" in names


def test_a_drive_that_is_not_steerable_is_exported_without_inputs(tmp_path):
    problem = Problem.from_preset("thesis").with_values({"model.friction": "stick-slip"})
    problem = problem.replace(drive=DCDrive((0, 0, 0)))
    variables = fmu_variables(problem)
    names = {v.name for v in variables}
    assert not [v for v in variables if v.causality == "input"]
    assert "frequency" not in names and "gap" in names and "x_m" in names
    # stepped through communication points, it is the DC drive's own run
    model = StageFmu(problem)
    period = problem.period
    h = period / 40
    _, rows = run_model(model, [h] * 4)
    ref = simulate(problem.with_values({"solver.sample_interval": h}), 4 * h)
    scale = float(np.abs(ref.x_m).max())
    assert scale > 0
    np.testing.assert_allclose(rows[:, 0], ref.x_m.values[1:], rtol=0, atol=1e-6 * scale)
    with pytest.raises(FmuError, match="direction_deg_1: not a parameter or input"):
        model.set("direction_deg_1", 10.0)


# ---------------------------------------------------------------------- StageFmu
def run_model(model, steps, inputs=None):
    """Step ``model`` by ``steps`` [s]; ``inputs(k)`` -> {name: value} before step k."""
    model.setup_experiment(0.0)
    model.exit_initialization_mode()
    t, rows = 0.0, []
    for k, h in enumerate(steps):
        for name, value in (inputs(k) if inputs else {}).items():
            model.set(name, value)
        model.do_step(t, h)
        t += h
        rows.append(model.outputs[:6])
    return t, np.array(rows)


def test_model_with_uneven_steps_is_one_simulate_run():
    """Steps not aligned with the drive cycle, tiny ones among them, land on the trajectory
    of one simulate run (the integrator runs on across communication points)."""
    problem = thesis_problem(CASES["combined"])
    rng = np.random.default_rng(3)
    steps = [*rng.uniform(1e-7, 9e-5, 30), *[1e-9] * 5, *[3.7e-5] * 3]
    steps.append(DURATION - math.fsum(steps))
    t_end, rows = run_model(StageFmu(problem), steps)
    _, expected = simulated(problem, DURATION, 1e-5)
    scale = scales(problem.parameters, expected)
    assert t_end == pytest.approx(DURATION, rel=1e-14)
    assert np.all(np.abs(rows[-1] - expected[-1]) <= 1e-9 * scale)
    one_call = Stepper(problem)
    one_call.advance_to(float(np.cumsum(steps)[20]))
    assert np.all(np.abs(rows[20] - np.r_[one_call.pose, one_call.velocity]) <= 1e-9 * scale)


def test_model_parameters_build_the_problem():
    model = StageFmu(thesis_problem(CASES["linear"]))
    model.set("gap", 1e-6)
    model.set("actuator_angles_deg_2", 125.0)
    model.set("frequency", 900.0)
    model.set("rtol", 1e-9)
    model.set("amplitude_V_3", 140.0)
    p = model.problem_from_values()
    assert p.parameters.gap == 1e-6
    assert p.parameters.actuator_angles_deg == (0.0, 125.0, 240.0)
    assert p.drive.frequencies == (900.0,) * 3
    assert p.drive.amplitudes == (150.0, 150.0, 140.0)
    assert p.solver.rtol == 1e-9
    assert p.model == model.problem.model
    model.set("gap", -1.0)
    with pytest.raises(ParameterError, match="gap: must be positive"):
        model.exit_initialization_mode()
    with pytest.raises(FmuError, match="not a parameter or input"):
        model.set("x_m", 1.0)


def test_model_refuses_out_of_order_calls():
    warnings = []
    model = StageFmu(thesis_problem(CASES["linear"]), log=warnings.append)
    with pytest.raises(FmuError, match="before the end of initialization"):
        model.do_step(0.0, 1e-5)
    model.setup_experiment(0.0)
    model.exit_initialization_mode()
    model.do_step(0.0, 1e-5)
    with pytest.raises(FmuError, match="must start where the last one ended"):
        model.do_step(5e-5, 1e-5)
    with pytest.raises(FmuError, match="finite and >= 0"):
        model.do_step(1e-5, -1e-5)
    model.set("amplitude_V_1", -3.0)
    with pytest.raises(ParameterError, match="amplitudes >= 0"):
        model.do_step(1e-5, 1e-5)
    model.set("amplitude_V_1", 150.0)
    model.do_step(1e-5 * (1 + 1e-15), 1e-5)  # the master's rounding is accepted
    model.do_step(2e-5, 0.0)  # an empty step changes nothing
    assert model.stepper.time == pytest.approx(2e-5, rel=1e-14)
    model.set("gap", 1e-6)  # fixed after initialization: refused with a warning
    assert model.get("gap") == 1e-5
    assert warnings and "fixed after initialization" in warnings[0]


def test_model_state_round_trip():
    model = StageFmu(thesis_problem(CASES["combined"]))
    run_model(model, [5e-4] * 2)
    state = model.get_state()
    model.do_step(1e-3, 5e-4)
    first = model.outputs
    model.set("direction_deg_1", 10.0)
    model.do_step(1.5e-3, 5e-4)
    model.set_state(state)
    assert model.get("direction_deg_1") == 75.0
    model.do_step(1e-3, 5e-4)
    np.testing.assert_array_equal(model.outputs, first)


# ---------------------------------------------------------------------- export
def test_export_refuses_what_is_not_an_fmu(tmp_path):
    problem = thesis_problem()
    with pytest.raises(ParameterError, match=r"ends in \.fmu"):
        export_fmu(problem, tmp_path / "stage.zip")
    (tmp_path / "folder.fmu").mkdir()
    with pytest.raises(ParameterError, match="is a folder"):
        export_fmu(problem, tmp_path / "folder.fmu")
    notes = tmp_path / "notes.fmu"
    notes.write_text("my notes")
    with pytest.raises(ParameterError, match="not an FMU; refusing"):
        export_fmu(problem, notes)
    assert notes.read_text() == "my notes"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder.fmu", "notes.fmu"]


# ---------------------------------------------------------------------- the FMU, with fmpy
@pytest.fixture(scope="module")
def fmpy():
    pytest.importorskip("pythonfmu")
    return pytest.importorskip("fmpy")


@pytest.fixture(scope="module")
def thesis_fmu(fmpy, tmp_path_factory):
    """The default thesis problem's FMU (directions 0, set through the inputs)."""
    return export_fmu(thesis_problem(), tmp_path_factory.mktemp("fmu") / "stage.fmu")


class Slave:
    """An FMU instance through fmpy's FMU2Slave, addressed by variable name."""

    def __init__(self, fmpy, path, start=None):
        from fmpy.fmi2 import FMU2Slave

        md = fmpy.read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.unzipped = fmpy.extract(str(path))
        self.fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=self.unzipped,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName="stage",
        )
        # fmpy's default logger prints the FMU's messages ("[ERROR] ...") to stdout
        self.fmu.instantiate(loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(start or {})
        self.fmu.exitInitializationMode()
        self.t = 0.0

    def set(self, values):
        for name, value in values.items():
            self.fmu.setReal([self.vr[name]], [float(value)])

    def get(self, names):
        return np.array(self.fmu.getReal([self.vr[n] for n in names]))

    def step(self, h):
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.unzipped, ignore_errors=True)


def directions(values):
    return {f"direction_deg_{j + 1}": v for j, v in enumerate(values)}


def test_exported_fmu_is_valid_fmi2(fmpy, thesis_fmu):
    from fmpy.validation import validate_fmu

    assert is_fmu(thesis_fmu)
    assert validate_fmu(str(thesis_fmu)) == []
    md = fmpy.read_model_description(str(thesis_fmu))
    assert md.fmiVersion == "2.0" and md.coSimulation.canGetAndSetFMUstate
    by_name = {v.name: v for v in md.modelVariables}
    assert by_name["x_m"].causality == "output" and by_name["x_m"].unit == "m"
    assert by_name["amplitude_V_1"].causality == "input" and by_name["amplitude_V_1"].unit == "V"
    assert by_name["gap"].causality == "parameter" and by_name["gap"].variability == "fixed"
    assert float(by_name["gap"].start) == 1e-5
    with zipfile.ZipFile(thesis_fmu) as archive:
        names = archive.namelist()
    assert "resources/problem.toml" in names and "binaries/linux64/FrictionStage.so" in names


@pytest.mark.parametrize("step", [1e-5, 1e-4])
@pytest.mark.parametrize("case", list(CASES))
def test_simulate_fmu_agrees_with_simulate_and_the_reference(fmpy, thesis_fmu, case, step):
    """The acceptance check: fmpy runs 3 ms of the thesis's cases; the outputs agree with
    simulate (same problem and drive) to 1e-9 and with the SciPy reference to 1e-6."""
    problem = thesis_problem(CASES[case])
    result = fmpy.simulate_fmu(
        str(thesis_fmu),
        stop_time=DURATION,
        output_interval=step,
        start_values=directions(CASES[case]),
        output=list(POSE_VELOCITY),
    )
    got = np.column_stack([result[name] for name in POSE_VELOCITY])
    times, expected = simulated(problem, DURATION, step)
    np.testing.assert_allclose(result["time"], times, rtol=0, atol=1e-15)
    scale = scales(problem.parameters, expected)
    assert np.all(np.abs(got - expected) <= 1e-9 * scale)
    _, xr, _ = reference_run(problem.parameters, problem.drive, DURATION, t_eval=times)
    reference = np.column_stack([xr[:, 33:36], xr[:, 0:3]])
    assert np.all(np.abs(got - reference) <= 1e-6 * scale)
    # the final pose component by component where it is not at rounding level
    moving = np.abs(reference[-1]) > 1e-9 * scale
    assert moving[[0, 1, 3, 4]].all()
    np.testing.assert_allclose(got[-1][moving], reference[-1][moving], rtol=1e-6)


def test_step_by_step_with_uneven_steps_agrees_with_simulate(fmpy, thesis_fmu):
    problem = thesis_problem(CASES["combined"])
    slave = Slave(fmpy, thesis_fmu, directions(CASES["combined"]))
    try:
        for h in [3.7e-5] * 27 + [1e-7] * 10 + [1e-5] * 100:
            slave.step(h)
        got = slave.get(POSE_VELOCITY)
        forces = slave.get([f"contact_force_{j}_N" for j in (1, 2, 3)])
    finally:
        slave.close()
    stepper = Stepper(problem)
    stepper.advance_to(slave.t)
    _, expected = simulated(problem, DURATION, 1e-5)
    scale = scales(problem.parameters, expected)
    assert np.all(np.abs(got - np.r_[stepper.pose, stepper.velocity]) <= 1e-9 * scale)
    np.testing.assert_allclose(forces, stepper.contact_forces, rtol=1e-9, atol=1e-9)


def test_inputs_changed_between_steps_match_a_stepper_driven_alike(fmpy, thesis_fmu):
    """Directions and amplitudes change every few steps; a Stepper given the same drive at
    the same instants ends at the same state."""
    schedule = {
        0: ((60, 60, 60), 150.0),
        7: ((75, 135, 15), 150.0),
        13: ((75, 135, 15), 120.0),
        21: ((90, 210, 330), (150.0, 100.0, 150.0)),
    }
    h = 1e-4
    slave = Slave(fmpy, thesis_fmu)
    stepper = Stepper(thesis_problem())
    outputs, expected = [], []
    try:
        for k in range(30):
            if k in schedule:
                dirs, amp = schedule[k]
                amps = np.broadcast_to(amp, 3)
                slave.set(directions(dirs))
                slave.set({f"amplitude_V_{j + 1}": a for j, a in enumerate(amps)})
                stepper.set_elliptical(dirs, amps)
            slave.step(h)
            stepper.advance_to((k + 1) * h)
            outputs.append(slave.get([*POSE_VELOCITY, "contact_force_1_N"]))
            expected.append(np.r_[stepper.pose, stepper.velocity, stepper.contact_forces[0]])
    finally:
        slave.close()
    outputs, expected = np.array(outputs), np.array(expected)
    scale = scales(StageParameters(), expected[:, :6])
    assert np.all(np.abs(outputs[:, :6] - expected[:, :6]) <= 1e-9 * scale)
    np.testing.assert_allclose(outputs[:, 6], expected[:, 6], rtol=1e-9, atol=1e-9)
    assert np.abs(outputs[-1, 2]) > 1e-6  # the last drive turns the stage


def test_a_parameter_takes_effect(fmpy, thesis_fmu):
    """gap = 1 um (section 4.1) set as an FMU parameter gives simulate's gap = 1 um run."""
    result = fmpy.simulate_fmu(
        str(thesis_fmu),
        stop_time=DURATION,
        output_interval=1e-4,
        start_values={**directions(CASES["linear"]), "gap": 1e-6},
        output=list(POSE_VELOCITY),
    )
    got = np.column_stack([result[name] for name in POSE_VELOCITY])
    _, expected = simulated(thesis_problem(CASES["linear"], **{"parameters.gap": 1e-6}), 3e-3, 1e-4)
    _, default_gap = simulated(thesis_problem(CASES["linear"]), 3e-3, 1e-4)
    scale = scales(StageParameters(), expected)
    assert np.all(np.abs(got - expected) <= 1e-9 * scale)
    assert np.abs(got[-1, 0] - default_gap[-1, 0]) > 1e-3 * scale[0]


def test_fmu_state_and_failed_steps(fmpy, thesis_fmu, capsys):
    slave = Slave(fmpy, thesis_fmu, directions(CASES["combined"]))
    try:
        slave.step(1e-3)
        state = slave.fmu.getFMUstate()
        slave.step(1e-3)
        first = slave.get(POSE_VELOCITY)
        slave.fmu.setFMUstate(state)
        slave.t = 1e-3
        slave.step(1e-3)
        np.testing.assert_array_equal(slave.get(POSE_VELOCITY), first)
        slave.fmu.freeFMUstate(state)
        # a bad input fails the step (fmi2Discard) with the reason logged; fixed, it goes on
        slave.set({"amplitude_V_2": -1.0})
        with pytest.raises(Exception, match="discard"):
            slave.fmu.doStep(currentCommunicationPoint=slave.t, communicationStepSize=1e-4)
        assert "[ERROR] doStep: directions, amplitudes: must be finite, amplitudes >= 0" in (
            capsys.readouterr().out
        )
        slave.set({"amplitude_V_2": 150.0})
        slave.step(1e-4)
    finally:
        slave.close()


def test_bad_parameter_fails_the_first_step_not_the_host(fmpy, thesis_fmu, capsys):
    slave = Slave(fmpy, thesis_fmu, {"gap": -1e-6})
    try:
        with pytest.raises(Exception, match="discard"):
            slave.step(1e-4)
        out = capsys.readouterr().out
        assert "[ERROR] exitInitializationMode failed: gap: must be positive" in out
    finally:
        slave.close()


def test_cli_export_fmu(fmpy, tmp_path):
    from frictionstage.cli import main

    out = tmp_path / "stage.fmu"
    assert (
        main(
            [
                "export-fmu",
                "--out",
                str(out),
                "--set",
                "gap=1e-6",
                "--set",
                "drive.directions_deg=[75,135,15]",
            ]
        )
        == 0
    )
    md = fmpy.read_model_description(str(out))
    start = {v.name: v.start for v in md.modelVariables}
    assert float(start["gap"]) == 1e-6 and float(start["direction_deg_2"]) == 135.0
    assert main(["export-fmu", "--out", str(out)]) == 0  # an FMU is replaced
    notes = tmp_path / "notes.fmu"
    notes.write_text("x")
    assert main(["export-fmu", "--out", str(notes)]) == 2
    assert notes.read_text() == "x"
    assert main(["export-fmu", "--out", str(notes), "--overwrite"]) == 0
    assert is_fmu(notes)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.fmu", "stage.fmu"]


def test_fmu_runs_in_a_host_that_is_not_python(fmpy, thesis_fmu, tmp_path):
    """A C host (tests/fmu_host.c) loads the FMU's binary with the environment that
    python_environment() gives, as Simulink, OpenModelica or Dymola would: the FMU starts
    this Python itself, gives simulate's numbers, and the host exits cleanly."""
    compiler = shutil.which("cc") or shutil.which("gcc")
    env = python_environment()
    if not sys.platform.startswith("linux") or compiler is None or "LD_PRELOAD" not in env:
        pytest.skip("needs Linux, a C compiler and a shared libpython")
    host = tmp_path / "fmu_host"
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(
        [compiler, "-O1", f"-I{headers}", "-o", str(host), str(HERE / "fmu_host.c"), "-ldl"],
        check=True,
        capture_output=True,
        timeout=120,
    )
    unzipped = tmp_path / "stage"
    with zipfile.ZipFile(thesis_fmu) as archive:
        archive.extractall(unzipped)
    md = fmpy.read_model_description(str(thesis_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs = [f"{vr[name]}={value}" for name, value in directions(CASES["combined"]).items()]
    result = subprocess.run(
        [
            str(host),
            str(unzipped / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"),
            str(unzipped),
            md.guid,
            str(DURATION),
            "1e-4",
            ",".join(str(vr[name]) for name in POSE_VELOCITY),
            *inputs,
        ],
        env={**os.environ, **env},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    got = np.array([float(line) for line in result.stdout.split()])
    problem = thesis_problem(CASES["combined"])
    _, expected = simulated(problem, DURATION, 1e-4)
    scale = scales(problem.parameters, expected)
    assert np.all(np.abs(got - expected[-1]) <= 1e-9 * scale)


# ---------------------------------------------------------------------- drive schedules
SCHEDULE = [
    {"cycles": 2, "drive": {"directions_deg": [60.0, 60.0, 60.0]}},
    {"duration": 0.55e-3, "rest": True},
    {"cycles": 1, "drive": {"directions_deg": [120.0, 120.0, 120.0], "amplitude": 120.0}},
]


def _schedule():
    from frictionstage.schedule import DriveSchedule

    return DriveSchedule.from_list(SCHEDULE)


def test_a_scheduled_model_is_simulate_schedule_whatever_the_steps():
    """Following the schedule the model ignores its drive inputs, changes the drive at the
    segment boundaries inside its communication steps (one of them, 2.55 ms, falls inside a
    step of 0.1 ms here), and lands on simulate_schedule's trajectory; the default
    experiment lasts the schedule.  With follow_schedule = 0 the inputs drive again."""
    from frictionstage.fmu import default_experiment
    from frictionstage.schedule import simulate_schedule

    problem = thesis_problem(CASES["linear"])
    schedule = _schedule()
    total = schedule.duration(problem)
    assert default_experiment(problem, schedule) == (0.0, pytest.approx(3.55e-3), 1e-4)
    assert "follow_schedule" in {v.name for v in fmu_variables(problem, schedule)}
    steps = [1e-4] * 35 + [total - 35e-4]
    model = StageFmu(problem, schedule=schedule)
    t_end, rows = run_model(model, steps, inputs=lambda k: directions((200.0, 10.0, 33.0)))
    ref = simulate_schedule(problem.with_values({"solver.sample_interval": 1e-5}), schedule)
    expected = np.array([float(ref[name][-1]) for name in POSE_VELOCITY])
    scale = scales(problem.parameters, np.array([expected]))
    assert t_end == pytest.approx(total, rel=1e-14)
    assert np.all(np.abs(rows[-1] - expected) <= 1e-9 * scale)
    # the inputs take over when the schedule is not followed
    own = StageFmu(problem, schedule=schedule)
    own.set("follow_schedule", 0)
    _, plain = run_model(own, [1e-3])
    _, expected_plain = simulated(problem, 1e-3, 1e-3)
    assert np.all(
        np.abs(plain[-1] - expected_plain[-1]) <= 1e-9 * scales(problem.parameters, expected_plain)
    )


def test_a_schedule_the_drive_cannot_take_is_refused_when_exported(tmp_path):
    from frictionstage.schedule import DriveSchedule

    bad = DriveSchedule.from_list([{"cycles": 1, "drive": {"amplitude": -1.0}}])
    with pytest.raises(ParameterError, match="schedule\\[0\\]"):
        export_fmu(thesis_problem(), tmp_path / "s.fmu", schedule=bad)
    assert not (tmp_path / "s.fmu").exists()


def test_an_exported_scheduled_fmu_runs_its_schedule_in_the_default_experiment(fmpy, tmp_path):
    """fmpy's simulate_fmu with no inputs and no stop time runs the default experiment: the
    whole schedule, ending where simulate_schedule ends."""
    from frictionstage.schedule import simulate_schedule

    problem = thesis_problem(CASES["linear"])
    path = export_fmu(problem, tmp_path / "timed.fmu", schedule=_schedule())
    md = fmpy.read_model_description(str(path))
    assert float(md.defaultExperiment.stopTime) == pytest.approx(3.55e-3)
    result = fmpy.simulate_fmu(str(path), output=list(POSE_VELOCITY))
    ref = simulate_schedule(problem.with_values({"solver.sample_interval": 1e-5}), _schedule())
    last = np.array([result[name][-1] for name in POSE_VELOCITY])
    expected = np.array([float(ref[name][-1]) for name in POSE_VELOCITY])
    scale = scales(problem.parameters, np.array([expected]))
    assert result["time"][-1] == pytest.approx(3.55e-3)
    assert np.all(np.abs(last - expected) <= 1e-9 * scale)
