"""The control point's common path (firmware/port/dg_port_isr.c dg_isr_crank): the captured teeth
drained through the decoder's short path in a loop without a call, so that a plain tooth costs the
handler a few instructions; the emulated firmware still steps exactly where the host firmware does
(measure_isr raises BudgetError otherwise), with cam edges and disturbed teeth too."""

import shutil

import pytest

pytest.importorskip("unicorn")
if shutil.which("powerpc-linux-gnu-gcc") is None:
    pytest.skip("powerpc-linux-gnu-gcc not installed (apt-get install gcc-powerpc-linux-gnu; .ci/run does)",
                allow_module_level=True)

from hil.budget import Emulator, build_elf  # noqa: E402
from hil.budget.isr import VEC_CRANK, RandomTeeth, measure_isr  # noqa: E402
from hil.budget.memory import MemoryModel  # noqa: E402
from hil.budget.replay import interval_positions, record_inputs  # noqa: E402
from plant.params import load_engine_params  # noqa: E402
from plant.scenarios import scenario  # noqa: E402

SENSORS = load_engine_params().sensors
# the edges one control point drains: a 120 deg interval's wheel positions, less the missing teeth's share
EDGES_PER_POINT = interval_positions() * (SENSORS.teeth - SENSORS.missing_teeth) / SENSORS.teeth
PLAIN_TOOTH_CYCLES = 36  # the handler's own cycles per drained edge at most (1072 / 19.3 = 55 before)


@pytest.fixture(scope="module")
def steady():
    sc = scenario("steady", duration_s=1.0)
    return sc, record_inputs("DOLMMPC", sc, 0)


def test_a_plain_tooth_costs_the_control_point_few_cycles(steady):
    sc, inputs = steady
    b = measure_isr("DOLMMPC", sc, inputs=inputs, emulator=Emulator(build_elf(), memory=MemoryModel(),
                                                                     breakdown=True))
    points = [e for e in b.events if e.kind == VEC_CRANK and e.step]
    assert len(points) > 60
    own = sum(e.functions.get("dg_isr_crank", 0) for e in points) / len(points)
    assert own / EDGES_PER_POINT <= PLAIN_TOOTH_CYCLES, (own, EDGES_PER_POINT)


def test_the_drain_steps_where_the_host_does_with_disturbed_teeth(steady):
    """Random lost, extra and moved teeth (the decoder's full path, in the middle of runs) and the
    cam edge in its order among the teeth: every control point where the host firmware has one."""
    sc, inputs = steady
    b = measure_isr("DOLMMPC", sc, inputs=inputs, teeth=RandomTeeth(11), memory=False, label=" + random teeth")
    assert b.steps > 30
