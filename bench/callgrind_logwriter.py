"""Instructions per record of the log-writer child's work (callgrind), with and without the Foxglove channels.

    python bench/callgrind_logwriter.py [--n 2000]

Builds bench_logwriter.py's streams (one ``/sim/state`` and one ``/fc/tick`` record per 2 ms exchange, the vehicle
flying a helix) of ``--n`` and ``2 n`` records, writes them to files, and runs ``sitl_common.logwriter.serve``
on each under ``valgrind --tool=callgrind`` in a process of its own (the stream read from its file, as the child
reads its pipe), instructions counted only from the call of ``serve`` to its return (``callgrind_control -i``).
The difference of the two totals over ``n`` is the child's user-space instructions per record, what does not
grow with the stream (opening and closing the file, the channels) subtracted (the wake-ups' kernel time is not
in it). Modes: the Foxglove
channels off (``SITL_FOXGLOVE_LOGS=0``) and in the file, with a geodetic home (LocationFix) as the processes
give one.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_logwriter import fc_records, sim_records, stream

from fc.log import TICK_FORMAT
from simlink.link.fastlink import STATE_FORMAT
from sitl_common.foxglove_out import LOGS_ENV

RUN = (
    "import io, json, os, subprocess, sys\n"
    "from sitl_common import foxglove_out, logwriter\n"
    "data = open(sys.argv[1], 'rb').read()\n"
    "meta = json.loads(sys.argv[3])\n"
    "foxglove_out.GeodeticHome.from_meta(meta).origin()  # the imports serve does first, outside the window\n"
    "def toggle(on):  # callgrind_control answers while this process runs code: spin until it has\n"
    "    p = subprocess.Popen(['callgrind_control', '-i', 'on' if on else 'off', str(os.getpid())],\n"
    "                         stdout=subprocess.DEVNULL)\n"
    "    while p.poll() is None:\n"
    "        pass\n"
    "toggle(True)\n"
    "rc = logwriter.serve(sys.argv[2], io.BufferedReader(io.BytesIO(data)), meta=meta)\n"
    "toggle(False)\n"
    "sys.exit(rc)\n"
)
META = {"arm_length_m": 0.255, "home": {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_m": 488.0}}


def instructions(stream_path: Path, out_dir: Path, env: dict[str, str]) -> int:
    out = out_dir / "callgrind.out"
    subprocess.run(["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}",
                    sys.executable, "-c", RUN,
                    str(stream_path), str(out_dir / "log.mcap"), json.dumps(META)],
                   check=True, capture_output=True, env={**os.environ, **env},
                   cwd=Path(__file__).resolve().parents[1])
    match = re.search(r"^totals:\s+(\d+)", out.read_text(), re.M)
    assert match is not None, f"{out}: no totals line"
    return int(match.group(1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=2000, help="records of the shorter stream")
    args = parser.parse_args()
    n = args.n
    builders = {"/sim/state": (STATE_FORMAT, sim_records), "/fc/tick": (TICK_FORMAT, fc_records)}
    modes = {"off": {LOGS_ENV: "0"}, "with Foxglove": {LOGS_ENV: "1"}}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        print(f"instructions per record (callgrind, serve over {n} and {2 * n} records, difference / {n}):")
        for topic, (fmt, records) in builders.items():
            paths = []
            for count in (n, 2 * n):
                path = root / f"{topic.strip('/').replace('/', '_')}_{count}.bin"
                path.write_bytes(stream(fmt, topic, records(count)))
                paths.append(path)
            line = []
            for mode, env in modes.items():
                short, long = (instructions(p, root, env) for p in paths)
                line.append(f"{mode} {(long - short) / n:,.0f}")
            print(f"  {topic}: " + ", ".join(line))


if __name__ == "__main__":
    main()
