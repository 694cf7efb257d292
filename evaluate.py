"""Evaluate a trained policy on every body of an experiment: ``python evaluate.py checkpoint=PATH``.

Writes into hydra's run directory: ``rollout.usdc`` (USD stage), ``preview.png``, ``report.md``,
``metrics.json`` and the gait plots. Pass the experiment the policy was trained with, e.g.
``python evaluate.py +experiment=large_bmi checkpoint=outputs/.../checkpoints``.
"""

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig

from shapeverse_warp.config import register
from shapeverse_warp.entry import check_run_dir, guarded, quiet_warp
from shapeverse_warp.errors import ConfigError

quiet_warp()
register()


@hydra.main(version_base=None, config_path="conf", config_name="config")
def main(cfg) -> None:
    from shapeverse_warp.evaluation import run_evaluation

    def evaluate():
        if not cfg.checkpoint:
            raise ConfigError("checkpoint: missing; use `python evaluate.py checkpoint=PATH`")
        return run_evaluation(cfg, cfg.checkpoint, Path(HydraConfig.get().runtime.output_dir))

    result = guarded(evaluate)
    print(f"evaluation written: {result['outputs']}")


if __name__ == "__main__":
    check_run_dir(sys.argv[1:])
    sys.exit(main())
