"""
A bag, opened with rosbags
==========================

Every run is a rosbag2 MCAP bag with the standard messages of the topic contract: here
2 s of the PI baseline recorded in engine mode (the same bag as the node graph records),
then read back with rosbags' ``AnyReader`` and the Jazzy typestore, as any ROS 2 tool
would read it.
"""

import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from stepper_interfaces import contract as c
from stepper_sim.config import load_run
from stepper_sim.graph.engine import run_engine

# the repository: the example runs from it or from examples/ (as the docs build runs it)
ROOT = next(p for p in (Path.cwd(), *Path.cwd().parents) if (p / "config/motor.yaml").exists())
CONFIG = ROOT / "config"

t, theta = [], []
with tempfile.TemporaryDirectory(prefix="gallery-") as folder:  # removed afterwards
    bag = Path(folder) / "pi_2s"
    run_engine(load_run(CONFIG / "pi_baseline.yaml", CONFIG / "motor.yaml"), 2.0, bag=bag)
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn in reader.connections:
            print(f"{conn.topic:28s} {conn.msgtype:40s} {conn.msgcount:6d} messages")
        encoder = [x for x in reader.connections if x.topic == c.ENCODER.name]
        for conn, stamp, raw in reader.messages(connections=encoder):
            msg = reader.deserialize(raw, conn.msgtype)
            t.append(stamp * 1e-9)
            theta.append(msg.position[0])

fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
ax.plot(t, theta, lw=0.8, color="tab:green")
ax.set(xlabel="t [s]", ylabel="theta [rad]", title=f"{c.ENCODER.name}: the measured rotor angle")
ax.grid(alpha=0.3)
(ROOT / "out").mkdir(exist_ok=True)  # shown below on a desktop; written for any machine
fig.savefig(ROOT / "out" / "open_a_bag.png", dpi=120)
print(f"figure: {ROOT / 'out' / 'open_a_bag.png'}")
plt.show()
assert len(t) == 8001 and np.all(np.diff(t) > 0)
