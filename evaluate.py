"""Evaluate a trained policy on every body of an experiment: ``python evaluate.py checkpoint=PATH``.

Writes ``rollout.usdc`` (USD stage), ``preview.png``, ``report.md``, ``metrics.json``, the gait plots and
``evaluation.json`` (success over start phases) into ``RUN/evaluation`` when the checkpoint lies in a run
directory RUN, else into hydra's run directory (``hydra.run.dir=PATH`` chooses). Pass the experiment the
policy was trained with, e.g. ``python evaluate.py +experiment=large_bmi checkpoint=outputs/.../checkpoints``,
or a shipped policy: ``python evaluate.py +experiment=population checkpoint=pretrained``.
"""

import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig

from shapeverse_warp.config import register
from shapeverse_warp.entry import guarded, quiet_warp, run_main
from shapeverse_warp.errors import ConfigError

quiet_warp()
register()


@hydra.main(version_base=None, config_path="conf", config_name="config")
def main(cfg) -> None:
    from shapeverse_warp.evaluation import check_pretrained_physiology, run_evaluation

    def evaluate():
        from shapeverse_warp.config import run_settings
        from shapeverse_warp.validation import validate_config

        if not cfg.checkpoint:
            raise ConfigError("checkpoint: missing; use `python evaluate.py checkpoint=PATH`")
        validate_config(cfg, "evaluate")
        check_pretrained_physiology(str(cfg.checkpoint), HydraConfig.get().runtime.choices.get("physiology"))
        # the one typed settings tree of the run, passed down from here
        return run_evaluation(run_settings(cfg), cfg.checkpoint, Path(HydraConfig.get().runtime.output_dir))

    result = guarded(evaluate)
    print(f"evaluation written: {result['outputs']}")


if __name__ == "__main__":
    from shapeverse_warp.evaluation import default_output_argv

    # Into the checkpoint's run directory (RUN/evaluation) unless hydra.run.dir says otherwise.
    sys.argv[1:] = default_output_argv(sys.argv[1:])
    sys.exit(run_main(main, sys.argv[1:], Path(__file__).parent / "conf", "evaluate"))
