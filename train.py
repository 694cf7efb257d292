"""Train one PPO policy for a population of body shapes: ``python train.py +experiment=large_bmi``.

Thin hydra entry point; the work is in :mod:`shapeverse_warp.training`. Outputs go to hydra's run
directory (``outputs/<date>/<time>/`` or ``hydra.run.dir=...``): ``.hydra/config.yaml``, ``checkpoints/``,
``metrics.csv``, TensorBoard events, and ``evaluation/`` (USD stage, preview, report) at the end.
Resume a killed run with the same ``hydra.run.dir`` and ``train.resume=true``; a directory that already
holds a run is refused otherwise (``train.overwrite=true`` replaces it). Ctrl-C (SIGINT) or SIGTERM finish
the current iteration, save a checkpoint and exit with 130 / 143.
"""

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig

from shapeverse_warp.config import register
from shapeverse_warp.entry import check_fresh_run_dir, clear_previous_run, guarded, quiet_warp, run_main

quiet_warp()
register()


@hydra.main(version_base=None, config_path="conf", config_name="config")
def main(cfg) -> None:
    from shapeverse_warp.config import run_settings
    from shapeverse_warp.training import run_training
    from shapeverse_warp.validation import validate_config

    run_dir = Path(HydraConfig.get().runtime.output_dir)

    def prepare():
        validate_config(cfg, "train")
        run = run_settings(cfg)  # the one typed settings tree of the run, passed down from here
        check_fresh_run_dir(cfg, run_dir)
        clear_previous_run(cfg, run_dir)
        return run

    run = guarded(prepare)
    checkpoint = guarded(run_training, run, run_dir)
    if checkpoint is not None:
        print(f"training finished: {checkpoint}")


if __name__ == "__main__":
    sys.exit(run_main(main, sys.argv[1:], Path(__file__).parent / "conf", "train"))
