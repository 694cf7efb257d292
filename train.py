"""Train one PPO policy for a population of body shapes: ``python train.py +experiment=large_bmi``.

Thin hydra entry point; the work is in :mod:`shapeverse_warp.training`. Outputs go to hydra's run
directory (``outputs/<date>/<time>/`` or ``hydra.run.dir=...``): ``.hydra/config.yaml``, ``checkpoints/``,
``metrics.csv``, TensorBoard events, and ``evaluation/`` (USD stage, preview, report) at the end.
Resume a killed run with the same ``hydra.run.dir`` and ``train.resume=true``.
"""

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig

from shapeverse_warp.config import register
from shapeverse_warp.entry import check_run_dir, guarded, quiet_warp

quiet_warp()
register()


@hydra.main(version_base=None, config_path="conf", config_name="config")
def main(cfg) -> None:
    from shapeverse_warp.training import run_training

    run_dir = Path(HydraConfig.get().runtime.output_dir)
    checkpoint = guarded(run_training, cfg, run_dir)
    if checkpoint is not None:
        print(f"training finished: {checkpoint}")


if __name__ == "__main__":
    check_run_dir(sys.argv[1:])
    sys.exit(main())
