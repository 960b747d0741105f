"""Every option of every config group composes; bad keys and values fail with clear messages."""

from pathlib import Path

import pytest
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf
from omegaconf.errors import ConfigAttributeError, ValidationError

from decovln.core.protocol import development_seeds
from decovln.pipeline.report.callback import SweepReport, check_experiment
from decovln.pipeline.report.sweep import expand_grid
from tests.conftest import CONF_DIR, compose_config

GROUPS = sorted(p.name for p in CONF_DIR.iterdir()
                if p.is_dir() and p.name not in ("experiment", "sizes") and not p.name.startswith("_"))
SCALES = sorted(p.stem for p in (CONF_DIR / "scale").glob("*.yaml"))
OPTIONS = [(g, p.stem) for g in GROUPS for p in sorted((CONF_DIR / g).glob("*.yaml"))]


def test_every_group_has_options():
    assert {"simulator", "dataset", "encoder", "memory", "policy", "expert", "correction", "task",
            "scale", "logger", "trainer"} <= set(GROUPS)


@pytest.mark.parametrize(("group", "option"), OPTIONS, ids=[f"{g}={o}" for g, o in OPTIONS])
def test_option_composes(group, option, tmp_path):
    cfg = compose_config([f"{group}={option}"], runs_dir=tmp_path)
    node = cfg if group == "scale" else cfg[group]
    if group in ("simulator", "dataset", "encoder", "memory", "policy", "expert", "correction", "task", "logger"):
        assert node.name, f"conf/{group}/{option}.yaml needs a 'name'"
    if group == "scale":
        assert cfg.scale_name == option


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize(("group", "option"), OPTIONS, ids=[f"{g}={o}" for g, o in OPTIONS])
def test_option_composes_at_every_scale(group, option, scale, tmp_path):
    """Per-plugin sizes (conf/sizes/<plugin>/<scale>.yaml) only reach the plugin that asks for them."""
    cfg = compose_config([f"{group}={option}", f"scale={scale}"], runs_dir=tmp_path)
    if group in ("policy", "memory", "simulator", "expert", "encoder", "correction", "dataset"):
        own = set(OmegaConf.load(CONF_DIR / group / f"{option}.yaml")) - {"defaults"}
        assert set(cfg[group]) == own | sized_keys(option, scale)


def sized_keys(plugin: str, scale: str) -> set[str]:
    """The keys conf/sizes/<plugin>/<scale>.yaml sets, with those of the sizes it extends."""
    path = CONF_DIR / "sizes" / plugin / f"{scale}.yaml"
    if not path.exists():
        return set()
    node = OmegaConf.load(path)
    keys = set(node) - {"defaults"}
    for parent in node.get("defaults", []):
        if parent != "_self_":
            keys |= sized_keys(plugin, parent)
    return keys


def test_defaults(tmp_path):
    cfg = compose_config([], runs_dir=tmp_path)
    assert cfg.scale_name == "small" and cfg.seed == 0
    assert Path(cfg.paths.cache) == tmp_path / "cache"


def test_mistyped_key_fails():
    with pytest.raises(ConfigCompositionException, match="sed"):
        compose_config(["sed=1"])


def test_mistyped_value_fails():
    with pytest.raises((ConfigCompositionException, ValidationError), match="seed"):
        compose_config(["seed=abc"])


def test_unknown_group_option_lists_available():
    with pytest.raises(ConfigCompositionException, match="Available options"):
        compose_config(["memory=no_such_strategy"])


def test_unknown_plugin_option_fails():
    with pytest.raises((ConfigCompositionException, ConfigAttributeError), match="no_such_option"):
        compose_config(["memory.no_such_option=3"])


def test_small_evaluates_100_of_300_episodes_over_20_houses_and_experiments_all():
    cfg = compose_config([])
    assert (cfg.simulator.num_val_unseen_scenes, cfg.dataset.num_episodes.val_unseen, cfg.eval.num_episodes) == (20, 300, 100)
    assert compose_config(["dataset=rxr_style"]).dataset.num_episodes.val_unseen == 300


EXPERIMENTS = sorted(p.stem for p in (CONF_DIR / "experiment").glob("*.yaml"))


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_experiment_composes_and_declares_its_sweep(name, tmp_path):
    text = (CONF_DIR / "experiment" / f"{name}.yaml").read_text()
    assert text.startswith("# @package _global_"), f"conf/experiment/{name}.yaml must start with '# @package _global_'"
    cfg = compose_config([f"+experiment={name}"], runs_dir=tmp_path, hydra=True)
    assert cfg.experiment_name == name
    params = OmegaConf.load(CONF_DIR / "experiment" / f"{name}.yaml").hydra.sweeper.params
    grid = expand_grid(OmegaConf.to_container(params), [])
    seeds = sorted({p.coords["seed"] for p in grid})
    assert not development_seeds(seeds) and len(seeds) >= (3 if name == "ablation_memory_weights" else 5), (
        f"conf/experiment/{name}.yaml: the sweep runs test worlds only (decovln/core/protocol.py), got seeds {seeds}")
    assert cfg.eval.num_episodes is None  # every episode of the split, not the main job's 100
    for override in sorted({o for p in grid for o in p.overrides if not o.startswith("seed=")}):  # every swept value composes
        compose_config([f"+experiment={name}", override], runs_dir=tmp_path)
    check_experiment(cfg)  # its report block names rows and sections its own sweep makes
    assert cfg.report.baseline is not None and cfg.report.claims and cfg.report.paper_source


def test_a_bad_report_block_stops_a_multirun_before_any_job(tmp_path, caplog):
    cfg = compose_config(["+experiment=ablation_tau", "report.baseline='tau = 2 m'"], runs_dir=tmp_path,
                         hydra=True)
    with pytest.raises(SystemExit):
        SweepReport().on_multirun_start(cfg)
    rows = "rows: tau = 1 m, tau = 3 m, tau = 6 m"
    assert f"report.baseline='tau = 2 m' is not a row of the table; {rows}" in caplog.text


def test_the_slurm_preset_runs_each_job_on_the_gpus_the_trainer_asks_for(tmp_path):
    cfg = compose_config(["hydra/launcher=slurm", "trainer=ddp", "trainer.devices=8", "trainer.num_nodes=2"],
                         runs_dir=tmp_path, hydra=True)
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher")
    assert (launcher.nodes, launcher.gpus_per_node, launcher.tasks_per_node) == (2, 8, 8)


def test_ablation_tau_sweeps_the_trust_region():
    cfg = OmegaConf.load(CONF_DIR / "experiment" / "ablation_tau.yaml")
    assert cfg.hydra.sweeper.params["correction.tau"] == "1.0,3.0,6.0"
    assert "override /correction: trust_region" in (CONF_DIR / "experiment" / "ablation_tau.yaml").read_text()


TABLES = [n for n in EXPERIMENTS if "rows" in OmegaConf.load(CONF_DIR / "experiment" / f"{n}.yaml").get("task", {})]


@pytest.mark.parametrize("name", ["pipeline", *TABLES])
def test_every_row_of_a_table_composes_and_the_baseline_is_a_row(name, tmp_path):
    cfg = compose_config(["+experiment=" + name] if name != "pipeline" else [], runs_dir=tmp_path)
    rows = cfg.task.rows
    assert cfg.task.baseline is None or cfg.task.baseline in rows
    for label, overrides in rows.items():
        compose_config([*(["+experiment=" + name] if name != "pipeline" else []), *overrides], runs_dir=tmp_path)
