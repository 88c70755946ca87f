"""Quick-start demo: start one simulated vehicle, fly it with the example client, stop it.

    python examples/demo_one_vehicle.py [--speedup S]

Starts ``sim-vehicle --instance 0`` (its own process: UDP 14580, sending to 14540), runs
``examples/offboard_position_ned.py`` against it, then stops the vehicle by its PID.
"""

import argparse
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--speedup", type=float, default=1.0, help="simulated s per wall s")
args = parser.parse_args()

vehicle = subprocess.Popen([sys.executable, "-m", "sim_vehicle.cli", "--instance", "0",
                            "--speedup", str(args.speedup)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
try:
    line = vehicle.stdout.readline()
    if not line:
        sys.exit(f"sim-vehicle did not start: {vehicle.stderr.read().strip()}")
    info = json.loads(line)["vehicles"][0]
    print(f"sim-vehicle pid {vehicle.pid}: sysid {info['sysid']}, bound {info['bind']}, "
          f"sending to {', '.join(info['peers'])}")
    client = Path(__file__).with_name("offboard_position_ned.py")
    result = subprocess.run([sys.executable, str(client)], check=False)
finally:
    if vehicle.poll() is None:
        os.kill(vehicle.pid, signal.SIGTERM)
        vehicle.wait(10)
    print(f"sim-vehicle pid {vehicle.pid} stopped")
sys.exit(result.returncode)
