"""Stale Fast DDS shared-memory files are found and removed; files in use are kept."""

import os
import subprocess
import sys
import time

from rads.shm import remove_stale_fast_dds_files, stale_fast_dds_files


def test_only_groups_no_live_process_uses_are_removed(tmp_path):
    for name in ("fastrtps_port9999", "fastrtps_port9999_el", "sem.fastrtps_port9999_mutex",
                 "fastrtps_abc", "fastrtps_abc_el", "unrelated_file"):
        (tmp_path / name).write_bytes(b"x")
    holder = subprocess.Popen([sys.executable, "-c", "import sys,time; f=open(sys.argv[1]); time.sleep(30)",
                               str(tmp_path / "fastrtps_abc_el")])
    try:
        deadline = time.monotonic() + 10
        while not any(os.readlink(f"/proc/{holder.pid}/fd/{fd}").endswith("fastrtps_abc_el")
                      for fd in os.listdir(f"/proc/{holder.pid}/fd")):
            assert time.monotonic() < deadline
            time.sleep(0.05)
        stale = {p.name for p in stale_fast_dds_files(tmp_path)}
        assert stale == {"fastrtps_port9999", "fastrtps_port9999_el", "sem.fastrtps_port9999_mutex"}
        assert remove_stale_fast_dds_files(tmp_path) == 3
        assert sorted(p.name for p in tmp_path.iterdir()) == ["fastrtps_abc", "fastrtps_abc_el", "unrelated_file"]
    finally:
        holder.kill()
        holder.wait()
