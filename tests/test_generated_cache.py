"""The rendering cache of a non-default rig (tpmgen.firmware.generated_dir_for) is shared by
processes that start at once: test workers, parallel sweeps. Each renders aside and the first
to finish renames its tree into place; none fails on another's half-made folder."""

from __future__ import annotations

import os
import subprocess
import sys

CODE = ("from tpmgen import config\nfrom tpmgen.firmware import generated_dir_for\n"
        "print(generated_dir_for(config.load_rig('ideal')))\n")


def test_processes_rendering_one_rig_at_once_all_get_the_whole_tree(tmp_path):
    env = {**os.environ, "TPMGEN_CACHE_DIR": str(tmp_path / "cache")}
    procs = [subprocess.Popen([sys.executable, "-c", CODE], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(3)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err for _, err in outs]
    folders = {out.strip() for out, _ in outs}
    assert len(folders) == 1
    folder = folders.pop()
    for precision in ("double", "float"):
        assert (tmp_path / "cache" / "generated").joinpath(folder).exists()
        assert os.path.exists(os.path.join(folder, precision, "tpm.h"))
    # Nothing left beside it: every process's private rendering was renamed or removed.
    assert os.listdir(tmp_path / "cache" / "generated") == [os.path.basename(folder)]
