"""The probes' copy of a checkpoint (imported by the probe scripts beside it)."""
import json
import shutil


def copy_checkpoint(src: str, dst: str, **slider) -> dict:
    """Copies checkpoint folder `src` to `dst` (replacing it) with the entries `slider` set in
    its `slider` description (e.g. `safe_lambda_max=5.0`, so that `paint_rs.Policy` serves
    every λ up to it for a probe); the original is not touched. Returns the copy's
    checkpoint.json."""
    shutil.rmtree(dst, ignore_errors=True)
    shutil.copytree(src, dst)
    with open(f"{dst}/checkpoint.json") as f:
        c = json.load(f)
    c["slider"].update(slider)
    with open(f"{dst}/checkpoint.json", "w") as f:
        json.dump(c, f)
    return c
