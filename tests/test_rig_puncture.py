"""The puncture on a rig: the supervisor in the real-time loop against the puncture rigs (in process,
the emulator with an embryo, a DAQ's force bridge), the same physics as the simulator's, and each fault
ending in the safe retract or the safe stop."""

import json
from dataclasses import replace
import subprocess
import sys
import time
import types

import cv2
import h5py
import numpy as np
import pytest

from cellpuncture.cli import main
from cellpuncture.core.errors import ConfigError
from cellpuncture.hardware.backends.hil import HilRig
from cellpuncture.hardware.backends.sim import EmbryoRow, PuncturePlant, PunctureSimRig, row_move_time
from cellpuncture.hardware.interfaces import Actuator, DeviceGone, DisplacementSensor, ForceSensor, check_row_target
from cellpuncture.plant.catalogue import get_plant
from cellpuncture.plant.contact import embryo, resolve_embryos
from cellpuncture.plant.sensors import ForceSensorParams, calibrate
from cellpuncture.puncture.campaign import CampaignSpec, prepare_puncture, puncture_one, run_campaign
from cellpuncture.puncture.rig_campaign import row_on_rig
from cellpuncture.puncture.row_record import ROW_FORMAT
from cellpuncture.puncture.rig_loop import LOG, puncture_on_rig
from cellpuncture.puncture.supervisor import PunctureSettings
from cellpuncture.records import read_record
from cellpuncture.sim.conditions import get_conditions

HIL = get_conditions("hil")
PLANT = HIL.apply(get_plant("book-ch3-lightly-damped"))
EMB = embryo("gastrula")
X0 = PunctureSettings().x_start_m


def _setup(mode="hybrid", seed=1):
    st = PunctureSettings(mode=mode)
    return st, prepare_puncture(EMB, st, conditions="hil", seed=seed)


def _sim_rig(seed=1):
    return PunctureSimRig(PLANT, HIL.dt_s, EMB, x0=X0, seed=seed)


def test_the_puncture_plant_is_the_simulators_to_the_last_bit():
    """Driven with the commands a simulated puncture applied, the rig's plant retraces its stage, tip and tear."""
    r = puncture_one(EMB, settings=PunctureSettings(mode="hybrid"), conditions="hil", seed=3)
    plant = PuncturePlant(PLANT, HIL.dt_s, EMB, x0=X0, seed=3)
    x, tip = np.empty(r.run.log.shape[0]), np.empty(r.run.log.shape[0])
    for k, u in enumerate(r.run["u"]):
        x[k], tip[k] = plant.x, plant.tip
        plant.advance(u)
    assert np.array_equal(x, r.run["x"]) and np.array_equal(tip, r.run["y_tip"])
    assert plant.torn_at_s == pytest.approx(r.run.torn_at_s, abs=1e-12) and plant.torn_at_s > 0


def test_the_puncture_rigs_implement_the_interfaces():
    rig = _sim_rig()
    hil = HilRig(47998, PLANT, force_calibration=calibrate(ForceSensorParams()))
    try:
        for r in (rig, hil):
            assert isinstance(r.actuator, Actuator) and isinstance(r.displacement, DisplacementSensor)
            assert isinstance(r.force, ForceSensor)
    finally:
        hil.close()
    plain = HilRig(47998, PLANT)
    assert plain.force is None  # no calibration, no force sensor
    plain.close()
    f0, t0 = rig.force.read(0.1)
    rig.write(rig.u0)
    assert rig.force.read(0.1)[1] > t0 and abs(f0) < 1e-3  # a new conversion, about 0 N at rest


@pytest.mark.parametrize("mode", ["hybrid", "position"])
def test_on_the_in_process_rig_a_puncture_is_the_simulators(mode):
    """Same embryo, laws and settings; only the noise draws differ: the same outcome, the tear within a
    millisecond of the simulator's, detected within 5 ms after it, on target within the settling band."""
    st, su = _setup(mode)
    rig = _sim_rig()
    res = puncture_on_rig(rig, su, realtime=False, target_depth_m=st.target_depth_m)
    ref = puncture_one(EMB, settings=st, conditions="hil", seed=1)
    s = res.summary()
    assert res.outcome == ref.outcome == "done", res.events
    assert [e["reason"] for e in res.events] == [e["reason"] for e in ref.events]
    assert abs(rig.plant.torn_at_s - ref.run.torn_at_s) < 1e-3, (rig.plant.torn_at_s, ref.run.torn_at_s)
    assert 0 < s["rupture_detected_s"] - rig.plant.torn_at_s <= 5e-3
    assert abs(s["target_error_um"]) <= st.settle_tol_m * 1e6
    assert s["peak_force_mN"] == pytest.approx(EMB.rupture_force_n * 1e3, abs=1.0)
    assert np.all((res["u"] >= PLANT.amplifier.v_min) & (res["u"] <= PLANT.amplifier.v_max))
    assert abs(res["y"][-1] - X0) < 1e-6 and abs(s["home_error_um"]) < 1.0  # home


@pytest.mark.parametrize("rest,surface", [(15e-6, 20e-6), (45e-6, None), (80e-6, None)])
def test_a_rig_above_the_start_is_brought_down_to_it_first(rest, surface):
    """5 um past the start (the chorion 5 um ahead), mid-stroke (a DAQ left at 0 V holds the book's
    piezo at 60 V through its amplifier's offset) and past the contact's 65 um travel limit (no embryo
    ahead yet: one within the stroke's reach could not be past the needle): the lead-in brings the
    needle down to the settings' 10 um, away from the embryo, then the approach runs from there (to the
    chorion and a puncture done, or to its travel limit and the retract) and comes home there, no kick
    into or out of the lead-in."""
    st, su = _setup()
    emb = EMB if surface is None else replace(EMB, surface_m=surface - X0)
    rig = _Writes(PunctureSimRig(PLANT, HIL.dt_s, emb, rest_m=rest, seed=1))
    if surface is None:
        rig.rig.plant.load(None)
    held = rig.u0
    res = puncture_on_rig(rig, su, realtime=False, target_depth_m=st.target_depth_m)
    s = res.summary()
    assert res.start_m == X0 and res.outcome == ("done" if surface else "no_contact"), (res.outcome, res.stop_reason)
    assert 80.0 <= s["lead_in_ms"] <= 90.0 and abs(s["home_error_um"]) < 1.0, s
    assert surface is None or abs(s["target_error_um"]) < 0.2, s
    assert abs(res.lead_log[0, 1] - rest) < 0.1e-6 and abs(res["xd"][0] - X0) < 1e-12
    n = res.lead_log.shape[0] - 1
    lead = np.array(rig.writes[:n])
    assert np.max(np.abs(np.diff(np.r_[held, lead]))) < 2.0
    assert np.max(np.abs(np.diff(np.r_[lead[-1], res["u"][:20]]))) < 1.0


def test_a_laser_beyond_the_travel_limit_is_refused_before_anything_moves():
    """A reading past the 112 um travel limit (here a laser whose offset is 200 um wrong) is not a
    needle to bring anywhere: the loop's safe stop before anything is written."""
    st, su = _setup()
    far = Faulty(_sim_rig(), "none", 0)
    read = far.rig.displacement.read
    far.displacement = types.SimpleNamespace(read=lambda timeout: (read(timeout)[0] + 200e-6, read(timeout)[1]))
    res = puncture_on_rig(far, su, realtime=False, target_depth_m=st.target_depth_m)
    assert res.outcome == "safe_stop" and res.stop_reason == (
        "the stage is at 210.000 um, beyond the travel limit (112 um): nothing moved (is the laser's scale or "
        "offset right? rig check)"), res.stop_reason
    assert far.writes == [] and res.ramp_u.size == 0 and res.lead_log.shape[0] == 0  # nothing written


class _Writes:
    """Records what a rig is written (the lead-in's voltages and the puncture's)."""

    def __init__(self, rig):
        self.rig, self.writes = rig, []
        self.actuator, self.displacement, self.force, self.clock = self, rig.displacement, rig.force, rig.clock
        self.v_min, self.v_max = rig.v_min, rig.v_max

    @property
    def u0(self):
        return self.rig.u0  # (the emulator's client learns it from its first reading)

    def write(self, volts):
        self.writes.append(volts)
        self.rig.write(volts)


@pytest.mark.parametrize("x0", [0.0, 4e-6, 9.7e-6])
def test_a_rig_below_the_start_is_brought_up_to_it_and_comes_home_there(x0):
    """At rest at 0 V (0 um), or where the way down's hysteresis left it (4 um), or 0.3 um below the start:
    coming home there would need less than 0 V (from 4 um the way back ended 2.9 um short, `not_home`,
    before the lead-in), so the position law first brings the needle up to the settings' 10 um along a
    quintic over the exit time (80 ms) and lets it settle (10 ms within 0.2 um); the puncture then
    starts at the start and comes home there. The lead-in's command is smooth and within the amplifier."""
    st, su = _setup()
    rig = _Writes(PunctureSimRig(PLANT, HIL.dt_s, EMB, rest_m=x0, seed=1))  # the embryo where the start puts it
    held = rig.u0
    res = puncture_on_rig(rig, su, realtime=False, target_depth_m=st.target_depth_m)
    s = res.summary()
    assert res.outcome == "done" and res.start_m == X0, (res.outcome, res.stop_reason)
    assert 80.0 <= s["lead_in_ms"] <= 90.0 and abs(s["home_error_um"]) < 1.0, s
    n = round(s["lead_in_ms"] / 1e3 / HIL.dt_s) - 1  # the lead-in's writes (its last period only reads)
    lead = np.array(rig.writes[:n])
    assert np.all((lead >= PLANT.amplifier.v_min) & (lead <= PLANT.amplifier.v_max))
    assert np.max(np.abs(np.diff(np.r_[held, lead]))) < 2.0  # no kick into it (from the voltage it held)
    assert abs(res["y"][0] - X0) < st.settle_tol_m and abs(res["xd"][0] - X0) < 1e-12  # from the start
    assert np.max(np.abs(np.diff(np.r_[lead[-1], res["u"][:20]]))) < 1.0  # none out of it
    # its periods in the log before the puncture's: the voltages written, its reference from where it rested
    L = res.lead_log
    assert L.shape == (n + 1, len(LOG)) and np.allclose(L[:n, 3], lead) and L[-1, 3] == lead[-1]
    assert np.allclose(L[:, 0], (np.arange(n + 1) - n - 1) * HIL.dt_s) and np.all(L[:, 4] == -1.0)
    assert abs(L[0, 6] - L[0, 1]) < 1e-12 and abs(L[0, 1] - x0) < 0.1e-6 and abs(L[-1, 6] - X0) < 1e-12
    assert np.isnan(L[:, [5, 7]]).all() and np.isfinite(L[:, [1, 2, 8, 9, 10, 11]]).all()
    assert np.array_equal(res.record_log, np.vstack([L, res.log]), equal_nan=True)


@pytest.mark.parametrize("fault,needle", [
    ("laser-nan", "the laser returned NaN while the needle was brought to its start"),
    ("force-nan", "the needle's force changed by +nan mN while it was brought to its start at 10 um (limit 5 mN"),
    ("touch", "the needle's force changed by +6.0 mN while it was brought to its start at 10 um (limit 5 mN: it "
              "touched something)"),
])
def test_a_fault_during_the_lead_in_is_the_loops_safe_stop_from_its_last_voltage(fault, needle):
    st, su = _setup()
    f = Faulty(PunctureSimRig(PLANT, HIL.dt_s, EMB, rest_m=0.0, seed=1), "none" if fault == "touch" else fault, 30)
    if fault == "touch":  # 6 mN more on the bridge from the 30th period: something in the way
        read = f.rig.force.read
        f.force = types.SimpleNamespace(read=lambda timeout: (read(timeout)[0] + (6e-3 if f.k >= 30 else 0.0),
                                                              read(timeout)[1]))
    res = puncture_on_rig(f, su, realtime=False, target_depth_m=st.target_depth_m)
    assert res.outcome == "safe_stop" and needle in res.stop_reason, res.stop_reason
    assert res.log.shape[0] == 0 and res.events == []  # the puncture never started
    # the lead-in's periods up to the faulty reading written (a NaN from after the 30th write, the touch
    # at it), then the ramp to 0 V from the last of them
    n = 30 if fault == "touch" else 31
    assert res.ramp_u.size > 0 and len(f.writes) == n + res.ramp_u.size and f.writes[n:] == list(res.ramp_u)
    assert res.lead_in_s == pytest.approx(n * HIL.dt_s)  # (the faulty period not counted)
    u = f.writes[n - 1]
    assert 0.0 < u and abs(res.ramp_u[0] - u) < 0.1 * u and res.ramp_u[-1] == 0.0
    assert res.lead_log.shape[0] == n and np.array_equal(res.lead_log[:, 3], f.writes[:n])  # what it wrote, logged


def test_a_lead_in_that_overshoots_into_the_chorion_stops_there():
    """The printed-damping stage (``book-ch3``) under laws on the default model: the lead-in from 0 V
    lags, winds up and overshoots the 10 um start to the chorion 10 um beyond it; the force guard stops
    it (a real contact, not an injected one), the loop ramps down."""
    st, su = _setup()
    rig = PunctureSimRig(HIL.apply(get_plant("book-ch3")), HIL.dt_s, EMB, rest_m=0.0, seed=1)
    tips = []
    write = rig.write
    rig.write = lambda volts: (write(volts), tips.append(rig.plant.tip))
    res = puncture_on_rig(rig, su, realtime=False, target_depth_m=st.target_depth_m)
    assert res.outcome == "safe_stop" and "while it was brought to its start" in res.stop_reason, res.stop_reason
    assert "it touched something" in res.stop_reason and max(tips) > X0 + EMB.surface_m  # into the chorion
    assert res.ramp_u.size > 0 and res.ramp_u[-1] == 0.0 and rig.plant.torn_at_s < 0  # spared


class Faulty:
    """Wraps a puncture rig; from period ``at`` on, injects one fault."""

    def __init__(self, rig, kind, at):
        self.rig, self.kind, self.at, self.k = rig, kind, at, 0
        self.actuator, self.clock = self, rig.clock
        self.displacement = _Reading(self, "displacement", "laser-nan")
        self.force = _Reading(self, "force", "force-nan")
        self.v_min, self.v_max, self.u0 = rig.v_min, rig.v_max, rig.u0
        self.writes = []

    def write(self, volts):
        self.k += 1
        self.writes.append(volts)
        if self.kind == "gone" and self.k > self.at:
            raise DeviceGone("unplugged")
        if self.kind == "slow" and self.at < self.k <= self.at + 15:
            time.sleep(2e-3)  # the loop's compute overruns its 1 ms period
        self.rig.write(volts)


class _Reading:
    """One of the faulty rig's sensors (``name``: displacement or force), NaN from the fault's period
    on when the fault is ``kind``."""

    def __init__(self, f, name, kind):
        self.f, self.name, self.kind = f, name, kind

    def read(self, timeout):
        if self.f.kind == "laser-stale" and self.name == "displacement" and self.f.at < self.f.k <= self.f.at + 3:
            return self.last  # the rig delivered nothing new: the reading before, its stamp too
        v, t = getattr(self.f.rig, self.name).read(timeout)
        self.last = (v, t)
        return (float("nan"), t) if self.f.kind == self.kind and self.f.k > self.f.at else (v, t)


def test_stale_laser_readings_are_counted_in_the_summary():
    """Three periods whose laser reading is the one before, stamp and all (an emulator that stalled): the
    summary counts them, three in a row; a rig that always delivers counts none."""
    st, su = _setup()
    res = puncture_on_rig(Faulty(_sim_rig(), "laser-stale", 100), su, realtime=False,
                          target_depth_m=st.target_depth_m)
    s = res.summary()
    assert (s["stale_readings"], s["stale_readings_in_a_row"]) == (3, 3) and res.outcome == "done"
    st, su = _setup()
    s = puncture_on_rig(_sim_rig(), su, realtime=False, target_depth_m=st.target_depth_m).summary()
    assert (s["stale_readings"], s["stale_readings_in_a_row"]) == (0, 0)


def test_a_nan_force_reading_is_the_sensor_fault_trip_and_a_retract_home():
    st, su = _setup()
    f = Faulty(_sim_rig(), "force-nan", 150)  # in contact, before the rupture
    res = puncture_on_rig(f, su, realtime=False, target_depth_m=st.target_depth_m)
    assert res.outcome == "sensor_fault" and not res.safe_stop
    assert [e["to"] for e in res.events][-2:] == ["retract", "tripped"]
    assert res.events[-2]["t_s"] == pytest.approx(0.150, abs=1.5e-3)
    assert abs(res["y"][-1] - X0) < 1e-6 and f.rig.plant.torn_at_s < 0  # home, the chorion spared
    assert np.max(np.abs(np.diff(res["u"]))) < 10.0  # a controlled retract, not a jump


def test_an_overrun_burst_is_the_watchdog_trip_and_a_retract():
    st, su = _setup()
    f = Faulty(_sim_rig(), "slow", 100)
    f.rig.clock.realtime = True
    res = puncture_on_rig(f, su, realtime=True, target_depth_m=st.target_depth_m, max_consecutive_overruns=10)
    retract = [e for e in res.events if e["to"] == "retract"]
    assert res.outcome == "watchdog" and retract, res.events
    assert res.overruns >= 10 and not res.safe_stop
    assert res.events[-1]["to"] == "tripped"


def test_an_overrun_burst_during_the_lead_in_is_the_loops_safe_stop():
    """Ten periods in a row late while the needle is brought up from 0 um (2 ms of work in a 1 ms
    period from the 20th): the lead-in stops there, nothing of the puncture runs, the output ramps down
    from the lead-in's last voltage, and the log shows the late periods."""
    st, su = _setup()
    f = Faulty(PunctureSimRig(PLANT, HIL.dt_s, EMB, rest_m=0.0, seed=1), "slow", 20)
    f.rig.clock.realtime = True
    res = puncture_on_rig(f, su, realtime=True, target_depth_m=st.target_depth_m, max_consecutive_overruns=10)
    assert res.outcome == "safe_stop" and res.log.shape[0] == 0, res.stop_reason
    assert res.stop_reason == "the loop overran 10 periods in a row while the needle was brought to its start"
    L = res.lead_log
    # the slow writes' periods' work; ten of them end it at the 30th period (a period or two just before
    # the 20th, late on a busy host, end it that much sooner: CI once saw 29)
    assert 28 <= L.shape[0] <= 32 and np.all(L[21:, 9] > HIL.dt_s) and np.all(L[-10:, 9] > HIL.dt_s)
    assert res.lead_in_overruns >= 10 and res.summary()["lead_in_overruns"] == res.lead_in_overruns
    assert res.ramp_u.size > 0 and res.ramp_u[0] == pytest.approx(L[-1, 3], rel=0.1) and res.ramp_u[-1] == 0.0


@pytest.mark.parametrize("kind, reason", [("laser-nan", "the laser returned NaN"), ("gone", "device gone")])
def test_losing_the_laser_or_the_device_is_the_loops_safe_stop(kind, reason):
    st, su = _setup()
    f = Faulty(_sim_rig(), kind, 120)
    res = puncture_on_rig(f, su, realtime=False, target_depth_m=st.target_depth_m)
    assert res.outcome == "safe_stop" and res.safe_stop and res.stop_reason.startswith(reason)
    if kind == "laser-nan":  # the ramp to 0 V, written to the end
        assert res.ramp_u.size == 50 and res.ramp_u[-1] == 0.0
        assert np.all(np.diff(f.writes[-50:]) <= 0)


def test_a_nan_laser_before_the_start_writes_nothing():
    st, su = _setup()
    f = Faulty(_sim_rig(), "laser-nan", -1)
    res = puncture_on_rig(f, su, realtime=False, target_depth_m=st.target_depth_m)
    assert res.outcome == "safe_stop" and "before the start" in res.stop_reason and f.writes == []


def test_a_rig_without_a_force_sensor_or_a_bad_limit_is_refused():
    st, su = _setup()
    rig = _sim_rig()
    rig.force = None
    with pytest.raises(ConfigError, match="no force sensor"):
        puncture_on_rig(rig, su, realtime=False, target_depth_m=st.target_depth_m)
    with pytest.raises(ConfigError, match="max_s"):
        puncture_on_rig(_sim_rig(), su, realtime=False, target_depth_m=st.target_depth_m, max_s=0.0)




def test_on_the_emulator_with_an_embryo_a_puncture_ends_on_target_and_home(free_port):
    """In real time over UDP: done, the emulator's tear detected within 5 ms after it (on the emulator's
    clock: the time of the reading at the detection, whose state is one period on from its tick).

    Up to three tries: the emulator shares this 2-core machine with the suite; a fault of ours fails all three.
    """
    st, su = _setup()
    cal = calibrate(ForceSensorParams(), seed=1)
    for attempt in range(3):
        port = free_port()
        emu = subprocess.Popen([sys.executable, "-m", "cellpuncture.cli", "hil", "serve", "--port", str(port),
                                "--embryo", "gastrula"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert "ready" in emu.stdout.readline()
        rig = HilRig(port, PLANT, x0=X0, force_calibration=cal)
        try:
            res = puncture_on_rig(rig, su, realtime=True, target_depth_m=st.target_depth_m)
        finally:
            rig.close()
        tail = emu.communicate(timeout=5)[0]
        torn_ms = _tears_ms(tail)[0] if "torn at" in tail else None
        s = res.summary()
        if res.outcome == "done":
            break
    assert res.outcome == "done", (res.events, res.stop_reason, tail)
    assert torn_ms is not None, tail
    assert -1e-3 <= s["rupture_reading_rig_clock_s"] - torn_ms * 1e-3 <= 5e-3, (s, torn_ms)
    assert abs(s["target_error_um"]) <= st.settle_tol_m * 1e6


def test_on_an_emulator_resting_at_0_v_the_client_leads_in_from_the_voltage_it_holds(free_port):
    """``hil serve --rest-um 0``: the emulator's needle rests at 0 um (a piezo at rest at 0 V, the
    embryo where the 10 um start puts it). Its readings say the voltage it holds, so the client starts
    from it (the hello commands nothing), leads in over UDP in real time, punctures and comes home at
    the start; the emulator's tear within 5 ms of the detection. Up to three tries (a 2-core machine: a
    run that did not end done, or whose lead-in a stall stretched past 100 ms; measured at stop 37, 6 runs
    each before and after its change: 81-89 ms but one of 116 ms, and one safe stop)."""
    st, su = _setup()
    cal = calibrate(ForceSensorParams(), seed=1)
    rest_u = PunctureSimRig(PLANT, HIL.dt_s, EMB, rest_m=0.0).u0
    for attempt in range(3):
        port = free_port()
        emu = subprocess.Popen([sys.executable, "-m", "cellpuncture.cli", "hil", "serve", "--port", str(port),
                                "--embryo", "gastrula", "--rest-um", "0"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
        assert "ready" in emu.stdout.readline()
        rig = _Writes(HilRig(port, PLANT, x0=X0, force_calibration=cal))
        try:
            y0, _ = rig.displacement.read(0.5)
            assert abs(y0) < 0.1e-6 and rig.rig.u0 == pytest.approx(rest_u, abs=1e-9)  # what it holds, said
            res = puncture_on_rig(rig, su, realtime=True, target_depth_m=st.target_depth_m)
        finally:
            rig.rig.close()
        tail = emu.communicate(timeout=5)[0]
        s = res.summary()
        if res.outcome == "done" and s["lead_in_ms"] <= 100.0:
            break
    assert res.outcome == "done" and res.start_m == X0, (res.events, res.stop_reason, tail)
    assert 80.0 <= s["lead_in_ms"] <= 100.0 and abs(s["home_error_um"]) < 1.0, s
    assert abs(res.lead_log[0, 1]) < 0.1e-6 and abs(res["y"][0] - X0) < st.settle_tol_m
    assert abs(rig.writes[0] - rest_u) < 2.0  # no kick into the lead-in from what the emulator held
    assert -1e-3 <= s["rupture_reading_rig_clock_s"] - _tears_ms(tail)[0] * 1e-3 <= 5e-3, (s, tail)


def test_hil_serve_refuses_a_rest_without_a_row_or_beyond_the_stroke(capsys):
    for args, needle in ((["--rest-um", "0"], "--rest-um rests a puncture rig's needle (valid: with --embryo STAGE)"),
                         (["--rest-um", "-1", "--embryo", "gastrula"],
                          "--rest-um = -1 is out of range (valid: 0 <= value <= ")):
        rc, cap = _cli(capsys, "hil", "serve", "--port", "47999", *args)
        assert rc == 2 and needle in cap.err and cap.err.count("\n") == 1 and cap.out == "", cap.err


def test_a_hil_rig_with_no_force_in_its_packets_is_refused_or_stops_safely(free_port):
    """A position-only emulator: a client with a force calibration is refused at its first read, before
    anything is commanded (the emulator says it has no force sensor); one that skipped that check (its
    ``emulated_sensor`` set) meets the first force read's sensor timeout, the loop's safe stop."""
    port = free_port()
    emu = subprocess.Popen([sys.executable, "-m", "cellpuncture.cli", "hil", "serve", "--port", str(port)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert "ready" in emu.stdout.readline()
    st, su = _setup()
    try:
        rig = HilRig(port, PLANT, x0=X0, force_calibration=calibrate(ForceSensorParams(), seed=1))
        with pytest.raises(ConfigError, match=f"the emulator at port {port} serves no embryo"):
            puncture_on_rig(rig, su, realtime=True, target_depth_m=st.target_depth_m)
        rig.sock.close()  # (no goodbye: the emulator serves on, as it never had this client)
        rig = HilRig(port, PLANT, x0=X0, force_calibration=calibrate(ForceSensorParams(), seed=1))
        rig.emulated_sensor = ForceSensorParams()
        try:
            res = puncture_on_rig(rig, su, realtime=True, target_depth_m=st.target_depth_m)
        finally:
            rig.close()
        emu.wait(timeout=5)
    finally:
        if emu.poll() is None:
            emu.kill()
    assert res.outcome == "safe_stop" and "no force reading" in res.stop_reason


def _tears_ms(tail: str) -> list[float]:
    """The emulator's closing line: when each chorion tore [ms] (-1 for '-')."""
    part = tail.split("torn at ")[1].split(" ms")[0]
    return [float(v) if v.strip() != "-" else -1.0 for v in part.split(",")]


def _emulate_row(port, *extra):
    emu = subprocess.Popen([sys.executable, "-m", "cellpuncture.cli", "hil", "serve", "--port", str(port),
                            "--embryo", "mixed", "--seed", "7", *extra],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert "ready" in emu.stdout.readline()
    return emu


def test_a_row_on_the_in_process_rig_is_the_campaigns_row():
    """The row's embryos are those `puncture --seed 7` draws; each is punctured, the stage moving one pitch
    (the sliding controller's settling time) between them."""
    row = EmbryoRow(resolve_embryos(None), "mixed", seed=7)
    st, su = _setup()
    rig = PunctureSimRig(PLANT, HIL.dt_s, x0=X0, seed=7, row=row)
    res = row_on_rig(rig, su, embryos=5, pitch_m=1.5e-3, realtime=False, target_depth_m=st.target_depth_m)
    camp = run_campaign(CampaignSpec(embryos=5, stage="mixed", conditions="hil", seed=7))
    drawn = [row.at(i * 1.5e-3) for i in range(5)]
    assert [e.rupture_force_n for e in drawn] == [r.embryo.rupture_force_n for r in camp["results"]]
    s = res.summary()
    assert s["success_rate"] == 1.0 and s["punctured"] == 5 and s["stop_reason"] == "completed"
    assert s["success_rate_ci95"] == pytest.approx([5 / (5 + 1.959964 ** 2), 1.0], abs=1e-6)  # Wilson at 5 of 5
    move = row_move_time(1.5e-3)
    assert all(abs(m - move) <= HIL.dt_s for m in res.moves_s[1:]) and res.moves_s[0] == 0.0
    for p, e in zip(res.punctures, drawn):  # each embryo's own chorion: the peak force is its rupture force
        assert p.summary()["peak_force_mN"] == pytest.approx(e.rupture_force_n * 1e3, abs=1.0)
    assert s["embryos_per_min"] == pytest.approx(60 * 5 / sum(r["cycle_s"] for r in res.rows()))
    assert row.at(0.75e-3) is None and row.at(-1.5e-3) is None  # between two places, before the first


def test_a_rows_summary_gives_the_stage_past_the_target_as_the_laser_read_it():
    """``mean_stage_past_target_um`` / ``max_stage_past_target_um``: the stage's furthest past the target
    from the detection until on target, by the laser, over the done embryos. At a 10 um target under
    1 ms the lurch after the tear carries the stage micrometres past it, as it does the campaign's
    (README, *Choosing the settings*); at the default 20 um only the laser's own readings are left."""
    row = EmbryoRow(resolve_embryos(None), "mixed", seed=7)
    got = {}
    for depth in (10e-6, 20e-6):
        st = PunctureSettings(mode="hybrid", target_depth_m=depth)
        rig = PunctureSimRig(PLANT, HIL.dt_s, x0=X0, seed=7, row=row)
        res = row_on_rig(rig, prepare_puncture(EMB, st, conditions="hil", seed=1), embryos=5, pitch_m=1.5e-3,
                         realtime=False, target_depth_m=depth)
        s, lines = res.summary(), res.rows()
        assert s["outcomes"] == {"done": 5}
        past = [r["stage_past_target_um"] for r in lines]
        assert s["mean_stage_past_target_um"] == pytest.approx(np.mean(past))
        assert s["max_stage_past_target_um"] == max(past)
        got[depth] = s
        if depth == 10e-6:
            camp = run_campaign(CampaignSpec(embryos=5, stage="mixed", conditions="hil", seed=7,
                                             target_depth_m=depth), workers=1)["summary"]
            assert s["mean_stage_past_target_um"] == pytest.approx(camp["mean_overshoot_um"], abs=1.0)
    assert got[10e-6]["mean_stage_past_target_um"] > 2.0
    assert got[20e-6]["max_stage_past_target_um"] < 1.0


def test_a_rows_first_cycle_counts_its_lead_in():
    """A row begun from a needle at rest at 0 V: the first embryo's cycle is its lead-in (81 ms) and its
    puncture, the next ones' the stage's move and the puncture (home at the start, no lead-in): the
    throughput counts every period the rig spent."""
    row = EmbryoRow(resolve_embryos(None), "mixed", seed=7)
    st, su = _setup()
    rig = PunctureSimRig(PLANT, HIL.dt_s, x0=X0, rest_m=0.0, seed=7, row=row)
    res = row_on_rig(rig, su, embryos=2, pitch_m=1.5e-3, realtime=False, target_depth_m=st.target_depth_m)
    first, second = res.rows()
    assert first["outcome"] == second["outcome"] == "done", res.rows()
    assert 80.0 <= first["lead_in_ms"] <= 90.0 and second["lead_in_ms"] == 0.0
    assert first["cycle_s"] == pytest.approx(first["lead_in_ms"] / 1e3 + first["puncture_s"])
    assert second["cycle_s"] == pytest.approx(second["move_s"] + second["puncture_s"])


def test_a_fault_during_the_stage_move_ends_the_row_and_says_why():
    class Stuck:
        def move_to(self, xyz):
            raise DeviceGone("the stage's controller is not answering")

    st, su = _setup()
    rig = PunctureSimRig(PLANT, HIL.dt_s, x0=X0, seed=7, row=EmbryoRow(resolve_embryos(None), "gastrula"))
    rig.stage = Stuck()
    res = row_on_rig(rig, su, embryos=3, pitch_m=1.5e-3, realtime=False, target_depth_m=st.target_depth_m)
    s = res.summary()
    assert s["punctured"] == 1 and s["success_rate"] == pytest.approx(1 / 3)
    assert s["stop_reason"] == "the stage's move to embryo 1: device gone: the stage's controller is not answering"
    rig.stage = None
    with pytest.raises(ConfigError, match="no XYZ stage"):
        row_on_rig(rig, su, embryos=2, pitch_m=1.5e-3, realtime=False, target_depth_m=st.target_depth_m)
    with pytest.raises(ConfigError, match="this stage moves along the row"):
        check_row_target((1e-3, 0.0, 0.0))


def test_a_row_beyond_the_simulated_stages_travel_is_refused_before_anything_moves(capsys, tmp_path):
    """Found by a 100-embryo row on the emulator: 148.5 mm of row on a 100 mm stage stopped at embryo 67
    with a bad-target error. Now the row is refused before the rig is opened, in the CLI and in the API."""
    st, su = _setup()
    rig = PunctureSimRig(PLANT, HIL.dt_s, x0=X0, seed=7, row=EmbryoRow(resolve_embryos(None), "gastrula"))
    writes = []
    rig.write = writes.append
    with pytest.raises(ConfigError, match=r"148\.5 mm long, beyond the stage's travel .* travel_mm = 100 mm"):
        row_on_rig(rig, su, embryos=100, pitch_m=1.5e-3, realtime=False, target_depth_m=st.target_depth_m)
    assert writes == []
    for backend in ("sim", "hil"):
        rc, cap = _cli(capsys, "rig", "puncture", "--backend", backend, "--embryos", "100", "--out", str(tmp_path))
        assert rc == 2 and "148.5 mm long, beyond the stage's travel" in cap.err and not any(tmp_path.iterdir())
    rc, cap = _cli(capsys, "rig", "puncture", "--embryos", "67", "--pitch-mm", "1.5", "--json")
    assert rc == 0 and json.loads(cap.out)["punctured"] == 67  # 99 mm: within


def test_no_embryo_under_the_needle_is_the_no_contact_trip():
    st, su = _setup()
    rig = PunctureSimRig(PLANT, HIL.dt_s, x0=X0, seed=7, row=EmbryoRow(resolve_embryos(None), "gastrula"))
    rig.stage.move_to((0.0, 0.75e-3, 0.0))  # half a pitch: between two embryos
    res = puncture_on_rig(rig, su, realtime=False, target_depth_m=st.target_depth_m)
    assert res.outcome == "no_contact" and np.nanmax(np.abs(res["f"])) < 1e-3


def test_a_row_on_the_emulator_in_real_time(free_port):
    """Three embryos over UDP, the emulator's stage moving on command: all done, each tear detected within
    5 ms after it on the emulator's clock, and each chorion's deformation at the tear, estimated from the
    laser and the force alone, within 0.6 um of its closed form (rupture force over stiffness; the
    simulated rig's truth is within 0.05 um of it, the estimate within 0.4 um of that). Up to three
    tries (the machine is shared: a row not all done, or a detection a stall made late; at stop 37 one CI
    run's row read a tear 7.5 ms after it)."""
    st, su = _setup()
    cal = calibrate(ForceSensorParams(), seed=1)
    row = EmbryoRow(resolve_embryos(None), "mixed", seed=7)
    closed = [row.at(i * 1.5e-3).deformation_at_rupture_m * 1e6 for i in range(3)]

    def delays(res, tail):
        tears = _tears_ms(tail)
        return [p.summary()["rupture_reading_rig_clock_s"] - torn * 1e-3 for p, torn in zip(res.punctures, tears)]

    def deformation_errors(res):
        return [abs(line["deformation_um"] - d) if line["deformation_um"] is not None else np.inf
                for line, d in zip(res.rows(), closed)]

    for attempt in range(3):
        port = free_port()
        emu = _emulate_row(port)
        rig = HilRig(port, PLANT, x0=X0, force_calibration=cal)
        try:
            res = row_on_rig(rig, su, embryos=3, pitch_m=1.5e-3, realtime=True, target_depth_m=st.target_depth_m)
        finally:
            rig.close()
        tail = emu.communicate(timeout=5)[0]
        if (res.summary()["success_rate"] == 1.0 and all(-1e-3 <= d <= 5e-3 for d in delays(res, tail))
                and max(deformation_errors(res)) <= 0.6):
            break
    assert res.summary()["success_rate"] == 1.0, (res.summary(), tail)
    tears = _tears_ms(tail)
    assert len(tears) == 3 and min(tears) > 0, tail
    assert all(-1e-3 <= d <= 5e-3 for d in delays(res, tail)), (delays(res, tail), tail)
    assert max(deformation_errors(res)) <= 0.6, ([r["deformation_um"] for r in res.rows()], closed)
    assert res.summary()["survival_judged"] == 3
    assert all(0.2 < m < 0.4 for m in res.moves_s[1:]), res.moves_s  # the move's 0.27 s, in real time


def test_the_emulators_row_resumed_at_an_embryo_puts_that_one_under_the_needle(free_port):
    """`hil serve --first-embryo 2` (for `rig puncture --resume`): the first puncture is the row's embryo 2,
    its peak at that embryo's rupture force (92.4 mN; the row's next nearest, 85.4 mN). The peak is the
    last reading before the tear: the force rises about 0.45 mN a period there, so a reading or two
    late under load reads 0.5-1 mN low (CI on 2026-12-17: 1.02 mN), hence up to 2.5 mN below, 0.5 mN
    above (the sensor's noise). Up to three tries (the machine is shared)."""
    st, su = _setup()
    cal = calibrate(ForceSensorParams(), seed=1)
    row = EmbryoRow(resolve_embryos(None), "mixed", seed=7)
    forces = [row.at(i * 1.5e-3).rupture_force_n for i in range(6)]
    tore = forces[2]
    for attempt in range(3):
        port = free_port()
        emu = _emulate_row(port, "--first-embryo", "2")
        rig = HilRig(port, PLANT, x0=X0, force_calibration=cal)
        try:
            res = puncture_on_rig(rig, su, realtime=True, target_depth_m=st.target_depth_m)
        finally:
            rig.close()
        emu.communicate(timeout=5)
        if res.outcome == "done":
            break
    peak = res.summary()["peak_force_mN"] * 1e-3
    assert res.outcome == "done" and tore - 2.5e-3 <= peak <= tore + 0.5e-3, (peak, tore)
    assert int(np.argmin([abs(peak - f) for f in forces])) == 2  # embryo 2's, of the row's six


def test_rig_puncture_cli_row(capsys, tmp_path):
    rc, cap = _cli(capsys, "rig", "puncture", "--embryos", "3", "--stage", "mixed", "--seed", "7", "--json",
                   "--out", str(tmp_path))
    s = json.loads(cap.out)
    assert rc == 0 and s["punctured"] == 3 and s["success_rate"] == 1.0 and s["outcomes"] == {"done": 3}
    lines = (tmp_path / "embryos.csv").read_text().splitlines()
    assert len(lines) == 4 and lines[0].startswith("embryo,move_s,stage_error_um,puncture_s,cycle_s,outcome")
    assert sorted(p.name for p in tmp_path.glob("*.h5")) == [f"rig_puncture_00{i}.h5" for i in range(3)]


def _cli(capsys, *argv):
    rc = main(list(argv))
    return rc, capsys.readouterr()


def _row_json(path):
    return json.loads((path / "row.json").read_text())


def test_a_row_is_written_as_it_goes_and_a_full_row_says_so(capsys, tmp_path):
    rc, cap = _cli(capsys, "rig", "puncture", "--embryos", "3", "--seed", "7", "--json", "--out", str(tmp_path))
    s = json.loads(cap.out)
    state = _row_json(tmp_path)
    assert rc == 0 and state["complete"] and state["punctured"] == 3 and state["embryos"] == 3
    assert state["summary"] == {k: v for k, v in s.items() if k != "files"} and state["stop_reason"] == "completed"
    assert state["config"]["seed"] == 7 and str(tmp_path / "row.json") in s["files"]
    assert not (tmp_path / "row.json.tmp").exists()
    # every option with its value, defaults too (format 2), in row.json and each embryo's record
    assert state["format"] == ROW_FORMAT == 2 and state["config"] == _full_config(seed=7)
    with h5py.File(tmp_path / "rig_puncture_002.h5") as f:
        recorded = json.loads(f.attrs["config"])
        assert {k: recorded[k] for k in _full_config()} == _full_config(seed=7) and recorded["embryo"] == 2


def _full_config(**given):
    """What a format-2 row.json records for `rig puncture --seed 7` on the sim backend with ``given``."""
    from cellpuncture.puncture.options import options_summary
    from cellpuncture.puncture.supervisor import PunctureSettings

    return {"backend": "sim", "mode": "hybrid", "force_law": "tde-pid-force", "seed": 7,
            "plant": "book-ch3-lightly-damped", "stage": "gastrula", "pitch_mm": 1.5, "rig": None,
            "way_out": "blend", "way_out_slew_V_per_s": None, "force_slew_V_per_s": None,
            "way_out_rate_V_per_s": 250.0, "way_out_plan": "stage", "idle_reference": "never-ahead",
            "drop_gate": True, "drop_gate_stiffness_N_per_mm": 10.0, "sensor_file": None,
            **options_summary(PunctureSettings()), **given}


@pytest.mark.parametrize("argv,begun,needle", [
    ((), {}, "has every embryo's files (3 of 3"),  # every option the row's: on to the next check
    (("--way-out", "lq"), {"way_out": "lq"}, "has every embryo's files (3 of 3"),
    # a default that changed since the row began: refused, naming it with the row's value
    (("--way-out", "lq"), {"way_out": "lq", "way_out_plan": "rest"},
     "--resume: way_out_plan = 'stage' is not the row's ('rest' in"),
    ((), {"idle_reference": "approach"}, "--resume: idle_reference = 'never-ahead' is not the row's ('approach' in"),
    ((), {"force_limit_mN": 120.0}, "--resume: force_limit_mN = 150.0 is not the row's (120.0 in"),
    ((), {"approach_speed_um_per_s": 100.0}, "--resume: approach_speed_um_per_s = 200.0 is not the row's (100.0"),
    (("--force-limit-mn", "120"), {}, "--resume: force_limit_mN = 120.0 is not the row's (150.0 in"),
    # a row begun before the sensor file (no sensor_file recorded) resumes with none; one with a file needs it
    ((), {"sensor_file": "__absent__"}, "has every embryo's files (3 of 3"),
    ((), {"sensor_file": "lab.toml"}, "--resume: sensor_file = None is not the row's ('lab.toml' in"),
])
def test_a_format_2_row_resumes_only_with_every_option_the_same(capsys, tmp_path, argv, begun, needle):
    """A format-2 row.json holds every option, defaults too: a row begun before a default changed is
    refused, not run on with the new default (a format-1 row cannot tell, see the test below)."""
    config = {k: v for k, v in _full_config(**begun).items() if v != "__absent__"}
    (tmp_path / "row.json").write_text(json.dumps({"format": 2, "config": config, "embryos": 3, "punctured": 3}))
    (tmp_path / "embryos.csv").write_text("embryo,outcome\n0,done\n1,done\n2,done\n")
    rc, cap = _cli(capsys, "rig", "puncture", "--embryos", "3", "--seed", "7", "--out", str(tmp_path), *argv,
                   "--resume")
    assert rc == 2 and needle in cap.err and cap.err.count("\n") == 1


def test_a_format_1_row_is_compared_as_it_was_recorded(capsys, tmp_path):
    """Its options as a format-1 row.json held them (those given or not at their default): the same
    options pass to the next check; the full record's would be refused (no way_out in it)."""
    legacy = {k: v for k, v in _full_config().items() if k in ("backend", "mode", "force_law", "seed", "plant",
                                                                 "stage", "pitch_mm", "rig")}
    (tmp_path / "embryos.csv").write_text("embryo,outcome\n0,done\n1,done\n2,done\n")
    lq = {**legacy, "way_out": "lq", "way_out_slew_V_per_s": None, "force_slew_V_per_s": None, "way_out_plan": "rest"}
    every = "has every embryo's files (3 of 3"
    for config, argv, needle in ((legacy, (), every), (lq, ("--way-out", "lq", "--way-out-plan", "rest"), every),
                                 (lq, ("--way-out", "lq"), "the row began with way_out_plan = 'rest' (")):
        (tmp_path / "row.json").write_text(json.dumps({"config": config, "embryos": 3, "punctured": 3}))
        rc, cap = _cli(capsys, "rig", "puncture", "--embryos", "3", "--seed", "7", "--out", str(tmp_path), *argv,
                       "--resume")
        assert rc == 2 and needle in cap.err and cap.err.count("\n") == 1


def test_a_row_json_of_another_format_is_refused(capsys, tmp_path):
    for fmt, needle in ((3, "has format 3, which this version does not read (valid: 1 to 2"),
                        (0, "has format 0, which this version does not read"), ("two", "is not a row's state")):
        (tmp_path / "row.json").write_text(json.dumps({"format": fmt, "config": _full_config(), "embryos": 3,
                                                       "punctured": 1}))
        rc, cap = _cli(capsys, "rig", "puncture", "--embryos", "3", "--seed", "7", "--out", str(tmp_path),
                       "--resume")
        assert rc == 2 and needle in cap.err and cap.err.count("\n") == 1


@pytest.mark.parametrize("fault", ["crash", "ctrl-c"])
def test_a_row_cut_short_keeps_every_embryo_before(monkeypatch, capsys, tmp_path, fault):
    """The third puncture never starts: a crash (an error nothing expected) or a Ctrl-C between two
    punctures. The first two embryos' records are on the disk whole, their CSV lines with them, and
    row.json says where the row stopped: a Ctrl-C as the row's own stop (exit 3), a crash as a row that
    did not end by itself (the error goes on up)."""
    from cellpuncture.puncture import rig_campaign

    real, calls = rig_campaign.puncture_on_rig, []

    def third_fails(*a, **k):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("the PC lost power") if fault == "crash" else KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(rig_campaign, "puncture_on_rig", third_fails)
    argv = ["rig", "puncture", "--embryos", "4", "--seed", "7", "--json", "--out", str(tmp_path)]
    if fault == "crash":
        with pytest.raises(RuntimeError, match="lost power"):
            main(argv)
    else:
        rc, cap = _cli(capsys, *argv)
        s = json.loads(cap.out)
        assert rc == 3 and s["punctured"] == 2 and s["stop_reason"] == "interrupted (Ctrl-C) at embryo 2"
    lines = (tmp_path / "embryos.csv").read_text().splitlines()
    assert len(lines) == 3 and [ln.split(",")[0] for ln in lines[1:]] == ["0", "1"]
    for i in range(2):
        with h5py.File(tmp_path / f"rig_puncture_00{i}.h5") as f:
            assert f.attrs["complete"] and json.loads(f.attrs["config"])["embryo"] == i
    assert not (tmp_path / "rig_puncture_002.h5").exists()
    state = _row_json(tmp_path)
    assert state["punctured"] == 2 and state["next_embryo"] == 2 and state["embryos"] == 4
    if fault == "crash":
        assert not state["complete"] and state["stop_reason"] == "RuntimeError: the PC lost power"
    else:
        assert state["complete"] and state["summary"]["punctured"] == 2
    # a new row there would write over it: refused, nothing touched
    before = (tmp_path / "embryos.csv").read_bytes()
    rc, cap = _cli(capsys, *argv)
    assert rc == 2 and "holds a row stopped at embryo 2 of 4 (valid: --resume" in cap.err
    assert (tmp_path / "embryos.csv").read_bytes() == before
    # resumed: embryos 2 and 3 of the same row (each its own chorion), the first two lines as they were
    # (after a crash, a line cut short as the power went: dropped, and that embryo punctured again)
    monkeypatch.setattr(rig_campaign, "puncture_on_rig", real)
    if fault == "crash":
        with open(tmp_path / "embryos.csv", "a") as f:
            f.write("2,0.27,0.0,0.4")
    rc, cap = _cli(capsys, *argv, "--resume")
    s = json.loads(cap.out)
    assert rc == 0 and s["resumed_at"] == 2 and s["punctured"] == 4 and s["success_rate"] == 1.0
    assert s["stop_reason"] == "completed" and _row_json(tmp_path)["complete"]
    text = (tmp_path / "embryos.csv").read_bytes()
    assert text.startswith(before) and len(text.splitlines()) == 5
    row = EmbryoRow(resolve_embryos(None), "gastrula", seed=7)
    with h5py.File(tmp_path / "rig_puncture_003.h5") as f:
        assert json.loads(f.attrs["config"])["embryo"] == 3 and f.attrs["complete"]
        assert np.nanmax(f["signals/f"][:]) * 1e3 == pytest.approx(row.at(3 * 1.5e-3).rupture_force_n * 1e3, abs=1.0)
    rc, cap = _cli(capsys, *argv, "--resume")
    assert rc == 2 and "has every embryo's files (4 of 4" in cap.err


LQ_ROW = {"way_out": "lq", "way_out_slew_V_per_s": 500.0, "force_slew_V_per_s": None}


@pytest.mark.parametrize("argv,needle,begun", [
    (("--embryos", "3", "--mode", "position", "--resume"),
     "--resume: mode = 'position' is not the row's ('hybrid' in", {}),
    (("--embryos", "5", "--resume"), "--resume: --embryos = 5 is not the row's (4 in", {}),
    (("--embryos", "3", "--seed", "8", "--resume"), "--resume: seed = 8 is not the row's (7 in", {}),
    (("--embryos", "3", "--way-out", "lq", "--resume"), "--resume: way_out = 'lq' is not the row's (None in", {}),
    (("--embryos", "3", "--resume"), "--resume: the row began with way_out = 'lq' (", LQ_ROW),
    (("--embryos", "3", "--way-out", "lq", "--way-out-slew", "700", "--resume"),
     "--resume: way_out_slew_V_per_s = 700.0 is not the row's (500.0 in", LQ_ROW),
    (("--embryos", "3", "--way-out", "lq", "--way-out-slew", "500", "--way-out-rate", "5000", "--resume"),
     "--resume: way_out_rate_V_per_s = 5000.0 is not the row's (None in", LQ_ROW),
    (("--embryos", "3", "--no-drop-gate", "--resume"), "--resume: drop_gate = False is not the row's (None in",
     {}),
    (("--embryos", "3", "--idle-reference", "approach", "--resume"),
     "--resume: idle_reference = 'approach' is not the row's (None in", {}),
    (("--embryos", "3", "--resume"), "--resume: the row began with idle_reference = 'stage' (",
     {"idle_reference": "stage"}),
    (("--embryos", "3", "--force-limit-mn", "120", "--resume"),
     "--resume: force_limit_mN = 120.0 is not the row's (None in", {}),
    (("--embryos", "3", "--resume"), "--resume: the row began with force_limit_mN = 100.0 (",
     {"force_limit_mN": 100.0}),
])
def test_a_row_resumed_with_other_options_is_refused(capsys, tmp_path, argv, needle, begun):
    """A format-1 row.json (no ``format``: before 2026-12-24, the options given or not at their default):
    each option the row began with, the way out's too: one given now that differs, or one the row began
    with and not given now."""
    (tmp_path / "row.json").write_text(json.dumps({
        "config": {"backend": "sim", "mode": "hybrid", "force_law": "tde-pid-force", "seed": 7,
                   "plant": "book-ch3-lightly-damped", "stage": "gastrula", "pitch_mm": 1.5, "rig": None, **begun},
        "embryos": 4 if "5" in argv else 3, "punctured": 1}))
    rc, cap = _cli(capsys, "rig", "puncture", "--seed", "7", "--out", str(tmp_path), *argv)
    assert rc == 2 and needle in cap.err and cap.err.count("\n") == 1


def test_resume_needs_a_row_to_go_on_with(capsys, tmp_path):
    for argv, needle in (((), "row.json does not exist (valid: the --out of a row begun before)"),
                         (("--embryos", "1"), "--resume goes on with a row in its --out directory"),):
        rc, cap = _cli(capsys, "rig", "puncture", "--embryos", "3", *argv, "--out", str(tmp_path / "x"),
                       "--resume")
        assert rc == 2 and needle in cap.err and cap.err.count("\n") == 1
        assert not (tmp_path / "x").exists()  # made for --out, removed again: empty
    (tmp_path / "row.json").write_text("{not json")
    rc, cap = _cli(capsys, "rig", "puncture", "--embryos", "3", "--out", str(tmp_path), "--resume")
    assert rc == 2 and "is not a row's state" in cap.err
    rc, cap = _cli(capsys, "rig", "puncture", "--embryos", "3", "--resume")
    assert rc == 2 and "--resume goes on with a row in its --out directory" in cap.err


def test_a_row_resumed_at_an_embryo_begins_there():
    """The simulated row's embryo `first` is at the stage's 0; the run numbers its lines from it, needs
    only the rest of the row's travel, and refuses a first embryo outside the row."""
    model = resolve_embryos(None)
    whole, resumed = EmbryoRow(model, "mixed", seed=7), EmbryoRow(model, "mixed", seed=7, first=3)
    assert resumed.at(0.0) == whole.at(3 * 1.5e-3) and resumed.at(1.5e-3) == whole.at(4 * 1.5e-3)
    with pytest.raises(ConfigError, match=r"--first-embryo = -1 is out of range \(valid: 0\.\.100000\)"):
        EmbryoRow(model, "mixed", first=-1)
    st, su = _setup()
    rig = PunctureSimRig(PLANT, HIL.dt_s, x0=X0, seed=7, row=resumed)
    res = row_on_rig(rig, su, embryos=5, pitch_m=1.5e-3, realtime=False, target_depth_m=st.target_depth_m,
                     first=3)
    assert [r["embryo"] for r in res.rows()] == [3, 4] and res.summary()["embryos"] == 2
    assert res.moves_s[0] == 0.0 and res.moves_s[1] > 0
    for p, i in zip(res.punctures, (3, 4)):
        assert p.summary()["peak_force_mN"] == pytest.approx(whole.at(i * 1.5e-3).rupture_force_n * 1e3, abs=1.0)
    with pytest.raises(ConfigError, match=r"the row's first embryo = 5 is out of range \(valid: 0\.\.4\)"):
        row_on_rig(rig, su, embryos=5, pitch_m=1.5e-3, realtime=False, target_depth_m=st.target_depth_m, first=5)
    rc = main(["hil", "serve", "--first-embryo", "2"])
    assert rc == 2


def test_a_ctrl_c_as_an_embryos_files_are_written_stops_the_row_after_that_embryo(tmp_path):
    import os
    import signal

    from cellpuncture.puncture.row_record import RowRecorder

    st, su = _setup()
    rig = PunctureSimRig(PLANT, HIL.dt_s, x0=X0, seed=7, row=EmbryoRow(resolve_embryos(None), "gastrula"))
    rec = RowRecorder(tmp_path, {"seed": 7}, 3)

    def add(line, p):
        os.kill(os.getpid(), signal.SIGINT)  # Ctrl-C mid-write
        rec.add(line, p)

    res = row_on_rig(rig, su, embryos=3, pitch_m=1.5e-3, realtime=False, target_depth_m=st.target_depth_m,
                     on_embryo=add)
    assert res.stop_reason == "interrupted (Ctrl-C) after embryo 0" and len(res.punctures) == 1
    with h5py.File(tmp_path / "rig_puncture_000.h5") as f:
        assert f.attrs["complete"]
    assert len((tmp_path / "embryos.csv").read_text().splitlines()) == 2 and rec.next_embryo == 1


def test_a_ctrl_c_while_an_embryos_files_are_written_waits_for_them():
    import os
    import signal

    from cellpuncture.puncture.row_record import interrupt_after

    done = []
    before = signal.getsignal(signal.SIGINT)  # Python's own handler; SIG_IGN where started in the background
    with pytest.raises(KeyboardInterrupt):
        with interrupt_after():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)
            done.append("the files")
    assert done == ["the files"] and signal.getsignal(signal.SIGINT) is before
    with interrupt_after():  # nothing caught: nothing raised
        done.append("more")


def test_rig_puncture_cli_on_the_sim_backend(capsys, tmp_path):
    rc, cap = _cli(capsys, "rig", "puncture", "--json", "--out", str(tmp_path))
    s = json.loads(cap.out)
    assert rc == 0 and s["outcome"] == "done" and s["backend"] == "sim"
    assert 0 < s["rupture_detected_s"] - s["simulated_tear_s"] <= 5e-3
    with h5py.File(s["record"]) as f:
        assert set(LOG[1:]) <= set(f["signals"]) and f["signals/f"].attrs["unit"] == "N"
        assert f.attrs["complete"]


@pytest.mark.parametrize("argv, needle", [
    (("--backend", "usb"), "--backend = 'usb' is not valid"),
    (("--backend", "daqmx"), "needs --rig"),
    (("--stage", "late"), "--stage = 'late' is not a stage (valid: blastula, gastrula, pharyngula, prehatching, "
                          "mixed)"),
    (("--embryos", "0"), "--embryos = 0 is out of range"),
    (("--pitch-mm", "0"), "--pitch-mm = 0.0 is out of range (valid: 0 < value <= 50 mm)"),
    (("--mode", "gentle"), "mode 'gentle' is not one of hybrid"),
    (("--max-s", "0"), "max_s = 0.0"),
    (("--seed", "-1"), "--seed = -1"),
    (("--way-out", "fast"), "--way-out = 'fast' is not valid (valid: blend, lq)"),
    (("--idle-reference", "ahead"), "--idle-reference = 'ahead' is not valid (valid: approach, stage, never-ahead)"),
    (("--way-out-slew", "0"), "--way-out-slew = 0.0 V/s is out of range (valid: 0 < slew < inf)"),
    (("--way-out-rate", "5000"), "--way-out-rate = 5000.0 V/s is the LQ way out's cost (valid: with --way-out lq"),
    (("--way-out", "lq", "--way-out-rate", "0"), "--way-out-rate = 0.0 V/s is out of range (valid: 0 < rate < inf)"),
    (("--force-slew", "0"), "--force-slew = 0.0 V/s is out of range (valid: 0 < slew < inf)"),
    (("--force-limit-mn", "250"), "--force-limit-mn = 250 mN is out of range (valid: 5 < value <= 200 mN"),
    (("--travel-limit-um", "5"), "--travel-limit-um = 5 um is out of range (valid: 10 < value <= "),
    (("--past-target-limit-um", "nan"), "--past-target-limit-um = nan um is out of range"),
    (("--puncture-timeout-s", "-1"), "--puncture-timeout-s = -1 s is out of range (valid: 0 < value <= 10 s"),
])
def test_rig_puncture_cli_errors(capsys, argv, needle):
    rc, cap = _cli(capsys, "rig", "puncture", *argv)
    assert rc == 2 and needle in cap.err and "Traceback" not in cap.err, cap.err
    assert cap.out == ""


def test_a_rig_s_trip_limits_from_the_cli(capsys, tmp_path):
    """``rig puncture --force-limit-mn 50`` on a blastula (this one tears at 98 mN): the force trip, at the
    first reading above 50 mN, and the safe retract home; exit 3; the summary and the record say which
    limits were in force, and the row's file records the limit given, for a resume."""
    rc, cap = _cli(capsys, "rig", "puncture", "--stage", "blastula", "--force-limit-mn", "50", "--json",
                   "--out", str(tmp_path))
    s = json.loads(cap.out)
    assert rc == 3 and s["outcome"] == "force_limit" and s["rupture_detected_s"] is None, s
    assert s["force_limit_mN"] == 50.0 and s["travel_limit_um"] == 112.0 and s["puncture_timeout_s"] == 0.5
    assert 50.0 < s["peak_force_mN"] < 52.0 and abs(s["home_error_um"]) < 1.0
    with h5py.File(s["record"]) as f:
        assert json.loads(f.attrs["config"])["force_limit_mN"] == 50.0
    rc, cap = _cli(capsys, "rig", "puncture", "--stage", "blastula", "--json")
    assert rc == 0 and json.loads(cap.out)["peak_force_mN"] > 90.0  # the default limit lets it tear


def test_a_row_stops_after_trips_in_a_row(capsys, tmp_path):
    """``--max-trips-in-a-row K`` (default 3): K punctures in a row that did not end done stop an
    unattended row, the needle home, the summary naming them; a done puncture between trips starts the
    count again; 0 never stops.  Seed 0's blastulas tear at 98.5, 102.6, 93.4, 108.2, 92.2 and 92.8 mN,
    so a 95 mN force trip trips embryos 0, 1 and 3."""
    from cellpuncture.puncture.rig_campaign import MAX_TRIPS_IN_A_ROW

    argv = ("rig", "puncture", "--embryos", "6", "--stage", "blastula", "--json")
    rc, cap = _cli(capsys, *argv, "--force-limit-mn", "95")
    s = json.loads(cap.out)
    assert rc == 3 and s["punctured"] == 6 and s["outcomes"] == {"force_limit": 3, "done": 3}, s
    assert s["stop_reason"] == "completed" and MAX_TRIPS_IN_A_ROW == 3
    rc, cap = _cli(capsys, *argv, "--force-limit-mn", "95", "--max-trips-in-a-row", "2", "--out", str(tmp_path))
    s = json.loads(cap.out)
    assert rc == 3 and s["punctured"] == 2 and s["outcomes"] == {"force_limit": 2}, s
    assert s["stop_reason"].startswith("2 trips in a row (embryos 0-1: force_limit, force_limit): the needle or "
                                       "the sensor rather than the embryos is the likely cause")
    assert json.loads((tmp_path / "row.json").read_text())["punctured"] == 2  # resumable from embryo 2
    rc, cap = _cli(capsys, *argv, "--force-limit-mn", "50")
    s = json.loads(cap.out)
    assert rc == 3 and s["punctured"] == 3 and s["stop_reason"].startswith("3 trips in a row (embryos 0-2"), s
    rc, cap = _cli(capsys, *argv, "--force-limit-mn", "50", "--max-trips-in-a-row", "0")
    s = json.loads(cap.out)
    assert rc == 3 and s["punctured"] == 6 and s["outcomes"] == {"force_limit": 6} and s["stop_reason"] == "completed"
    rc, cap = _cli(capsys, "rig", "puncture", "--max-trips-in-a-row", "-1")
    assert rc == 2 and "--max-trips-in-a-row = -1 is out of range (valid: 0..1000" in cap.err


def test_a_rig_s_target_depth_and_approach_speed_from_the_cli(capsys, tmp_path):
    """``rig puncture --target-depth-um 30 --approach-speed-um-s 400``: on target within the settling
    tolerance of its own target (the rupture's reading plus 30 um), the contact sooner, both in the
    summary; a row records them for a resume."""
    rc, cap = _cli(capsys, "rig", "puncture", "--json")
    base = json.loads(cap.out)
    rc2, cap = _cli(capsys, "rig", "puncture", "--json", "--target-depth-um", "30", "--approach-speed-um-s", "400")
    s = json.loads(cap.out)
    assert rc == rc2 == 0 and s["outcome"] == base["outcome"] == "done", s
    assert (s["target_depth_um"], s["approach_speed_um_per_s"]) == (30.0, 400.0)
    assert (base["target_depth_um"], base["approach_speed_um_per_s"]) == (20.0, 200.0)
    assert abs(s["target_error_um"]) <= 0.25 and s["contact_s"] < 0.6 * base["contact_s"]
    rc, cap = _cli(capsys, "rig", "puncture", "--embryos", "2", "--target-depth-um", "30", "--out", str(tmp_path),
                   "--json")
    assert rc == 0 and json.loads((tmp_path / "row.json").read_text())["config"]["target_depth_um"] == 30.0


def test_a_rig_file_s_trips_set_the_limits_and_the_options_override_them(capsys, tmp_path):
    """``[trips]`` in a rig file sets the puncture's limits on that rig (the template's commented table,
    uncommented, is the settings' defaults); an option given overrides the file's; a file's value out
    of range is refused naming the file and its key."""
    from cellpuncture.hardware.rig import parse_rig
    from cellpuncture.hardware.rig_template import rig_template
    from cellpuncture.puncture.supervisor import PunctureSettings
    from cellpuncture.puncture.options import TRIP_LIMITS

    text = rig_template("hil")[0]
    on = "\n".join(line[2:] if line.startswith("# ") else line for line in text.splitlines())
    st = PunctureSettings()
    assert parse_rig(text).trip_limits == {}
    assert parse_rig(on).trip_limits == pytest.approx({t.field: getattr(st, t.field) for t in TRIP_LIMITS})
    rig = tmp_path / "trips.toml"
    rig.write_text('[rig]\nbackend = "sim"\n\n[trips]\nforce_limit_mn = 50.0\n')
    rc, cap = _cli(capsys, "rig", "puncture", "--rig", str(rig), "--stage", "blastula", "--json")
    s = json.loads(cap.out)
    assert rc == 3 and s["outcome"] == "force_limit" and s["force_limit_mN"] == 50.0, s
    rc, cap = _cli(capsys, "rig", "puncture", "--rig", str(rig), "--stage", "blastula", "--force-limit-mn", "140",
                   "--json")
    s = json.loads(cap.out)
    assert rc == 0 and s["outcome"] == "done" and s["force_limit_mN"] == 140.0, s
    rig.write_text('[rig]\nbackend = "sim"\n\n[trips]\nforce_limit_mn = 250.0\n')
    rc, cap = _cli(capsys, "rig", "puncture", "--rig", str(rig))
    assert rc == 2 and cap.err == (f"error: {rig}: [trips] force_limit_mn = 250 mN is out of range (valid: 5 < value "
                                   "<= 200 mN, above the switch force, within the force sensor's rated range)\n")
    rig.write_text('[rig]\nbackend = "sim"\n\n[trips]\npuncture_timeout_s = -1.0\n')
    rc, cap = _cli(capsys, "rig", "check", "--rig", str(rig))
    assert rc == 2 and "[trips] puncture_timeout_s = -1.0 is out of range (valid: 0 < value <= 10 s)" in cap.err


def test_a_rig_s_flexure_is_the_drop_gate_s_stiffness(capsys, tmp_path):
    """``[force] flexure_n_per_mm``: the stiffness the supervisor's drop gate takes on that rig, recorded
    with the puncture (default: the default sensor's 10 N/mm)."""
    rig = tmp_path / "rig.toml"
    rig.write_text('[rig]\nbackend = "sim"\n\n[force]\nchannel = "ai1"\nscale_mn_per_v = 20.0\n'
                   'flexure_n_per_mm = 25.0\n')
    for argv, want in (((), 10.0), (("--rig", str(rig)), 25.0)):
        out = tmp_path / f"out{want:g}"
        rc, cap = _cli(capsys, "rig", "puncture", *argv, "--out", str(out), "--json")
        assert rc == 0, cap.err
        with h5py.File(out / "rig_puncture.h5") as f:
            assert json.loads(f.attrs["config"])["drop_gate_stiffness_N_per_mm"] == want


def test_a_force_trip_beyond_what_a_rig_s_bridge_reads_is_refused(capsys, tmp_path, monkeypatch):
    """On a device rig the force trip must lie within what its ``[force]`` channel reads once tared: a
    bridge of 10 mN/V on +/-10 V reads 100 mN, less a 20 mN tare 80 mN, where the reading saturates and
    the default 150 mN trip could never fire.  Refused before the device is opened, naming the option
    and the range; a limit within it gets as far as opening the device."""
    from cellpuncture.core.errors import CellpunctureError
    from cellpuncture.hardware.backends import device
    from cellpuncture.hardware.rig import parse_rig
    from cellpuncture.hardware.rig_template import rig_template

    text = rig_template("daqmx")[0]
    assert parse_rig(text).force_reads_n == pytest.approx(0.18)  # the template's: 200 mN less 20
    rig = tmp_path / "r10.toml"
    rig.write_text(text.replace("scale_mn_per_v = 20.0", "scale_mn_per_v = 10.0"))
    assert parse_rig(rig.read_text()).force_reads_n == pytest.approx(0.08)
    rc, cap = _cli(capsys, "rig", "check", "--rig", str(rig), "--json")
    assert rc == 0 and json.loads(cap.out)["force_reads_mN"] == pytest.approx(80.0)
    reads = f"within what {rig}'s [force] reads once tared (input span x scale_mn_per_v, less max_tare_mn)"
    for argv, needle in (((), f"--force-limit-mn's default, 150 mN, is out of range (valid: 5 < value <= 80 mN, "
                              f"above the switch force, {reads}): give --force-limit-mn"),
                         (("--force-limit-mn", "90"), "--force-limit-mn = 90 mN is out of range (valid: 5 < value "
                                                      f"<= 80 mN, above the switch force, {reads})")):
        rc, cap = _cli(capsys, "rig", "puncture", "--rig", str(rig), *argv)
        assert rc == 2 and needle in cap.err and cap.err.count("\n") == 1, cap.err
    def opened(cfg):
        raise CellpunctureError(f"opened {cfg.name}")

    monkeypatch.setattr(device, "open_device", opened)
    rc, cap = _cli(capsys, "rig", "puncture", "--rig", str(rig), "--force-limit-mn", "70")
    assert rc == 2 and cap.err == "error: opened my-rig\n", cap.err


def test_a_row_on_a_rig_with_the_way_out_that_never_steps(capsys, tmp_path):
    """``rig puncture --way-out lq --way-out-slew 500 --force-slew 500``: the same supervisor on the rig loop
    with both limits, each embryo done, no voltage change larger than 0.5 V (plus the DAC's step) from the
    contact until on target in any record, and the row's file says how it was begun."""
    rc, cap = _cli(capsys, "rig", "puncture", "--embryos", "2", "--way-out", "lq", "--way-out-slew", "500",
                   "--force-slew", "500", "--out", str(tmp_path), "--json")
    s = json.loads(cap.out)
    assert rc == 0 and s["outcomes"] == {"done": 2}, s
    lsb = 10.0 / 2 ** 16 * 12.0
    for i in range(2):
        with h5py.File(tmp_path / f"rig_puncture_00{i}.h5") as f:
            u, stage = f["signals/u"][:], f["signals/stage"][:]
        inside = (stage[:-1] >= 1) & (stage[:-1] <= 3) & (stage[1:] >= 1) & (stage[1:] <= 3)
        assert inside.sum() > 100 and np.max(np.abs(np.diff(u))[inside]) <= 0.5 + lsb + 1e-9
    config = json.loads((tmp_path / "row.json").read_text())["config"]
    assert (config["way_out"], config["way_out_slew_V_per_s"], config["force_slew_V_per_s"]) == ("lq", 500.0, 500.0)


def test_rig_plot_draws_each_record_of_a_row_and_refuses_what_is_not_one(capsys, tmp_path):
    """``rig plot DIR``: a PNG per ``rig_puncture_NNN.h5`` (beside each, or in ``--out``); a file that is
    not a rig puncture's record is one line, before anything is drawn."""
    row = tmp_path / "row"
    rc, _ = _cli(capsys, "rig", "puncture", "--backend", "sim", "--embryos", "2", "--out", str(row))
    assert rc == 0
    rc, cap = _cli(capsys, "rig", "plot", str(row), "--out", str(tmp_path / "figs"))
    assert rc == 0 and cap.out.count("wrote ") == 2, cap
    for i in range(2):
        assert cv2.imread(str(tmp_path / "figs" / f"rig_puncture_00{i}.png")).shape == (1000, 800, 3)
    rc, cap = _cli(capsys, "rig", "plot", str(row / "rig_puncture_001.h5"))
    assert rc == 0 and (row / "rig_puncture_001.png").is_file()
    camp = tmp_path / "camp"
    assert main(["puncture", "--embryos", "1", "--out", str(camp)]) == 0
    capsys.readouterr()
    csv = tmp_path / "trace.csv"
    csv.write_text("t,f_mN\n0,0\n")
    for args, needle in (([str(camp / "campaign.h5")], "campaign.h5: not a rig puncture's record (no signals t, y, "
                                                        "f, u, stage, rho, xd, fd; valid: a record of 'rig puncture "
                                                        "--out')"),
                         ([str(csv)], "trace.csv: not a rig puncture's record (valid: an .h5 file of 'rig puncture "
                                      "--out')"),
                         ([str(row), str(tmp_path / "none.h5")], "none.h5: cannot read (no such file or directory)")):
        rc, cap = _cli(capsys, "rig", "plot", *args)
        assert rc == 2 and needle in cap.err and cap.err.count("\n") == 1 and "wrote" not in cap.out, cap.err
        assert cap.err.count("not a rig puncture's record") <= 1, cap.err  # said once


def test_hil_serve_refuses_a_bad_embryo(capsys):
    rc, cap = _cli(capsys, "hil", "serve", "--embryo", "late", "--port", "47999")
    assert rc == 2 and "--embryo = 'late' is not a stage" in cap.err and cap.out == ""


def test_a_rig_file_at_another_rate_is_refused(capsys, tmp_path):
    p = tmp_path / "rig.toml"
    p.write_text('[rig]\nbackend = "hil"\nrate_hz = 2000.0\n')
    rc, cap = _cli(capsys, "rig", "puncture", "--rig", str(p))
    assert rc == 2 and "rate_hz = 2000.0" in cap.err and "valid: 1000" in cap.err, cap.err


def test_rig_puncture_from_a_needle_resting_at_0_v_leads_in_first(capsys, tmp_path):
    """``--rest-um 0``: the simulated rig as a real one is at power-up; the lead-in first, then a puncture
    done and home at the start, its record holding both; the option refused off the simulator and beyond
    the contact's travel."""
    rc = main(["rig", "puncture", "--backend", "sim", "--rest-um", "0", "--json", "--out", str(tmp_path)])
    s = json.loads(capsys.readouterr().out)
    assert rc == 0 and s["outcome"] == "done" and 80.0 <= s["lead_in_ms"] <= 90.0, s
    assert abs(s["home_error_um"]) < 1.0 and abs(s["target_error_um"]) < 0.2, s
    sig, _, _ = read_record(s["record"])  # the record: the lead-in from 0 um (t < 0, stage -1), then the puncture
    lead = sig["t"] < 0
    assert lead.sum() == round(s["lead_in_ms"] / 1e3 / HIL.dt_s) and np.all(sig["stage"][lead] == -1.0)
    assert abs(sig["y"][0]) < 0.1e-6 and np.all(np.diff(sig["t"]) > 0) and np.all(sig["stage"][~lead] >= 0)
    assert sig["t"].size == lead.sum() + s["periods"]
    png = cv2.imread(s["figure"])  # its figure beside the record, the lead-in in it
    assert s["figure"] == str(tmp_path / "rig_puncture.png") and png.shape == (1000, 800, 3)
    for args, needle in ((["--backend", "hil"], "--rest-um is for the sim backend (backend = 'hil': a rig's "
                                                "needle rests where it is; the emulator's where 'hil serve --rest-um' "
                                                "puts it)"),
                         ([], "--rest-um = 70.0 is out of range (valid: 0 <= value < 65 um")):
        rc = main(["rig", "puncture", *args, "--rest-um", "70" if not args else "0"])
        err = capsys.readouterr().err
        assert rc == 2 and needle in err and err.count("\n") == 1, err


def test_a_false_detection_on_a_rig_is_found_on_target_and_backed_out_of(capsys):
    """``rig puncture --mode force --approach-speed-um-s 1000 --no-drop-gate``: by the force alone the
    fixed-rate blend's pull back to its ramp reads as a tear; on target the intact chorion still bears
    tens of millinewtons, so the supervisor on the rig loop backs out (``intact``, exit 3) instead of
    calling it done, the simulated rig confirming that nothing tore. With the gate (the default) the
    pull-back, which the stage's retreat explains, is no tear: the chorion tears and the puncture is
    done."""
    argv = ("rig", "puncture", "--mode", "force", "--approach-speed-um-s", "1000", "--json")
    rc, cap = _cli(capsys, *argv, "--no-drop-gate")
    s = json.loads(cap.out)
    assert rc == 3 and s["outcome"] == "intact" and s["simulated_tear_s"] is None, s
    assert s["rupture_detected_s"] is not None and abs(s["home_error_um"]) < 1.0 and not s["safe_stop"]
    rc, cap = _cli(capsys, *argv)
    s = json.loads(cap.out)
    assert rc == 0 and s["outcome"] == "done" and 0 < s["simulated_tear_s"] < s["rupture_detected_s"], s
