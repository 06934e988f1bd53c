"""station/lcm_pump.py: Python LCM handlers stay safe beside a Python worker thread, and subscribers see
messages when they would under Drake's LcmInterfaceSystem."""

import json
import subprocess
import sys

import numpy as np
import pytest
from drake import lcmt_panda_command
from pydrake.common.value import AbstractValue
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem
from pydrake.systems.primitives import VectorLogSink

from dexgrasp_system import paths
from dexgrasp_system.station.lcm_pump import LcmPump


def test_python_handlers_beside_a_worker_thread_run_clean_and_miss_nothing():
    # Under Drake's LcmInterfaceSystem the same script dies with SIGSEGV within about 2 s (station/lcm_pump.py);
    # it runs in a child process so that a crash fails this test instead of ending the session.
    out = subprocess.run([sys.executable, str(paths.REPO_DIR / "tools" / "lcm_gil_race.py"), "--pump", "python",
                          "--sim-seconds", "3"], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["sim_time_s"] == 3.0 and res["received"] == res["published"] == 3001


def _first_seen(pump_kind: str) -> np.ndarray:
    """Times (s) at which a subscriber in the same diagram sees utimes change: a 10 ms publisher, 1 ms clock."""
    from pydrake.systems.framework import LeafSystem

    class Utime(LeafSystem):  # the subscriber's latest utime as a vector, for the log
        def __init__(self):
            super().__init__()
            self._msg = self.DeclareAbstractInputPort("msg", AbstractValue.Make(lcmt_panda_command()))
            self.DeclareVectorOutputPort("utime", 1, lambda c, o: o.SetAtIndex(0, self._msg.Eval(c).utime))

    class Clock(LeafSystem):  # the published message's utime: the publish time
        def __init__(self):
            super().__init__()
            self.DeclareAbstractOutputPort("msg", lambda: AbstractValue.Make(lcmt_panda_command()), self._calc)

        def _calc(self, context, out):
            m = lcmt_panda_command()
            m.utime = int(round(context.get_time() * 1e6))
            out.set_value(m)

    lcm = DrakeLcm("memq://")
    b = DiagramBuilder()
    b.AddSystem(LcmInterfaceSystem(lcm) if pump_kind == "interface" else LcmPump(lcm))
    pub = b.AddSystem(LcmPublisherSystem.Make("CH", lcmt_panda_command, lcm, publish_period=0.01))
    b.Connect(b.AddSystem(Clock()).get_output_port(), pub.get_input_port())
    sub = b.AddSystem(LcmSubscriberSystem.Make("CH", lcmt_panda_command, lcm))
    u = b.AddSystem(Utime())
    b.Connect(sub.get_output_port(), u.get_input_port())
    log = b.AddSystem(VectorLogSink(1, publish_period=0.001))
    b.Connect(u.get_output_port(), log.get_input_port())
    d = b.Build()
    sim = Simulator(d)
    for k in range(1, 11):  # in pieces, as the trial loop runs it
        if pump_kind == "python":
            lcm.HandleSubscriptions(0)
        sim.AdvanceTo(0.005 * k)
    data = log.FindLog(sim.get_context())
    t, utime = data.sample_times(), data.data()[0]
    change = np.flatnonzero(np.diff(utime) != 0) + 1
    return np.column_stack([t[change], utime[change] * 1e-6])


def test_a_subscriber_sees_each_message_when_it_would_under_lcm_interface_system():
    ours, drakes = _first_seen("python"), _first_seen("interface")
    assert len(drakes) >= 4
    np.testing.assert_allclose(ours, drakes, atol=1e-9)
    assert (ours[:, 0] - ours[:, 1] <= 0.001 + 1e-9).all()  # seen within one clock period of being sent


def test_the_pump_refuses_what_is_not_an_lcm():
    with pytest.raises(TypeError, match="DrakeLcmInterface"):
        LcmPump(object())
