"""The command line: help everywhere, run on the smoke manifest, bench JSON, variant errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest


def _cli(repo_root, *args, env=None):
    return subprocess.run([sys.executable, "-m", "pipeline", *args], capture_output=True,
                          text=True, cwd=repo_root, env=env, timeout=600)


@pytest.mark.parametrize("args", [[], ["run"], ["validate"], ["bench"], ["bench", "tracer"]])
def test_help_everywhere(repo_root, args):
    r = _cli(repo_root, *args, "--help")
    assert r.returncode == 0 and "usage:" in r.stdout


@pytest.mark.slow
def test_run_smoke_says_which_stages_ran(repo_root, smoke_run, tmp_path):
    root, r = smoke_run
    assert r.returncode == 0, r.stderr
    assert "stages run:" in r.stdout
    from pipeline.stages import IMPLEMENTED, STAGE_ORDER

    missing = [s for s in STAGE_ORDER if s not in IMPLEMENTED]
    if missing:
        assert "not implemented yet (not run): " + ", ".join(missing) in r.stdout
    # The eval stage: one report per test scene and a summary listing every method.
    summary = json.loads((root / "eval" / "summary.json").read_text())
    (scene,) = summary["scenes"].values()
    assert set(scene["methods"]) == {"pt", "sdtree", "oracle-d1", "oracle-d2", "oracle-d3",
                                     "samples"}
    for m in scene["methods"].values():
        assert len(m["rmse"]) == 2 and all(r > 0 for r in m["rmse"]) and m["unbiased"] is not None
    # Every task folder records what its hash is made of; the run root has the resolved manifest.
    import yaml

    from pipeline.manifest import load_manifest, parse_manifest
    from pipeline.runner.task import task_hash

    resolved = yaml.safe_load((root / "manifest.resolved.yaml").read_text())
    assert (parse_manifest(resolved).model_dump()
            == load_manifest(repo_root / "manifests/smoke.yaml").model_dump())
    assert resolved["runner"]["device"] == "cpu" and "hierarchy" in resolved
    # train_r: every network of Fig. 7 on both input sets, beside the raw sample means, the
    # all-black field and the second GT, on the depths dense enough (smoke: depth 3 has 2 GT
    # samples a block, so 1 and 2).
    rep = json.loads((root / "train_r" / "report.json").read_text())
    kinds = {"image-direction", "image", "direction", "direction-image"}
    assert set(rep["networks"]) == kinds | {f"{k}+extended" for k in kinds}
    for n in rep["networks"].values():
        assert n["depths"] == [1, 2]
        assert {(r["spb"], r["depth"]) for r in n["rows"]} == {(s, d) for s in (1, 4)
                                                                for d in (1, 2)}
        for r in n["rows"]:
            assert all(isinstance(r[k], float) for k in ("network", "raw", "black",
                                                           "noise_floor"))
            assert r["black"] > r["noise_floor"]  # the second GT beats black everywhere
            # The conserving output keeps the samples' energy (the kernel mixes a tile's
            # pixels, whose fields differ: close, not equal).
            assert 0.5 < r["energy_total"] < 2.0
        assert [r["spp"] for r in n["image"]] == [16, 64]
        assert n["ratio"] > 0 and n["black_ratio"] > 0
    # bench reconstruct: the checkpoint on a scene file, through scenegen and groundtruth again.
    train_r = json.loads((root / "train_r" / "index.json").read_text())["tasks"]
    scenes = json.loads((root / "scenegen" / "index.json").read_text())["tasks"]
    args = ["bench", "reconstruct", "--checkpoint",
            str(root / "train_r" / train_r["image-direction+extended"]), "--scene",
            str(root / "scenegen" / scenes["slit-room.base"] / "scene.xml"), "--width", "32",
            "--crops", "1", "--out", str(tmp_path / "rec"), "--json"]
    b = _cli(repo_root, *args)
    assert b.returncode == 0, b.stderr
    rec = json.loads(b.stdout)
    assert rec["kind"] == "image-direction" and rec["inputs"] == "extended"
    assert rec["depths"] == [1, 2]
    assert {(r["spb"], r["depth"]) for r in rec["rows"]} == {(s, d) for s in (1, 4, 16)
                                                              for d in (1, 2)}
    assert [r["spp"] for r in rec["image"]] == [16, 64, 256]
    worst = max(r["network"] / r["raw"] for r in rec["rows"] if r["spb"] <= 4)
    assert rec["ratio"] == pytest.approx(worst)
    assert rec["black_ratio"] > 0 and rec["image_ratio"] > 0
    assert all(r["noise_floor"] is not None for r in rec["rows"])  # every crop has a 2nd GT
    assert rec["prior_samples"] is None  # smoke has no validation split to choose one on
    # A prior worth a billion samples is the network alone: the stored (no) prior's scores.
    b = _cli(repo_root, *args, "--prior-samples", "1e9")
    assert b.returncode == 0, b.stderr
    strong = json.loads(b.stdout)
    assert strong["prior_samples"] == 1e9 and abs(strong["ratio"] / rec["ratio"] - 1) < 1e-4
    # --untrained: the same configuration freshly initialized, on the same cached GT; seeded,
    # so a second run scores the same, and it is not the trained weights' score.
    b = _cli(repo_root, *args, "--untrained")
    assert b.returncode == 0, b.stderr
    fresh = json.loads(b.stdout)
    assert fresh["untrained"] is True and rec["untrained"] is False
    assert fresh["prior_samples"] is None and fresh["kind"] == rec["kind"]
    assert fresh["ratio"] != pytest.approx(rec["ratio"], rel=1e-3)
    again = json.loads(_cli(repo_root, *args, "--untrained").stdout)
    assert again["ratio"] == fresh["ratio"] and again["rows"] == fresh["rows"]
    b = _cli(repo_root, *args, "--prior-samples", "-1")
    assert b.returncode == 2 and "--prior-samples" in b.stderr
    b = _cli(repo_root, *args, "--prior-samples", "blend")  # smoke trains no blend head
    assert b.returncode == 2 and "no blend head" in b.stderr
    # train_q: both phases ran; the ranking and Fig. 10 are in its metrics.
    q_index = json.loads((root / "train_q" / "index.json").read_text())["tasks"]
    q_folder = root / "train_q" / q_index["q"]
    qm = json.loads((q_folder / "metrics.json").read_text())
    assert len(qm["pretrain"]["loss"]) == 6 and qm["finetune"]["episodes"] == 2
    assert qm["finetune"]["actions"] > 0
    assert {"pick_accuracy", "always_refine", "spearman_mean"} <= set(qm["ranking"])
    parts = qm["fig10"]["partitions"]
    assert set(parts) == {"adaptive", "uniform-d1", "uniform-d2", "uniform-d3", "greedy"}
    assert (q_folder / "q.safetensors").is_file() and (q_folder / "report.md").is_file()
    # bench adaptive: Fig. 10 on a scene file with the trained Q-network.
    b = _cli(repo_root, "bench", "adaptive", "--checkpoint", str(q_folder), "--scene",
             str(root / "scenegen" / scenes["slit-room.base"] / "scene.xml"), "--width", "16",
             "--crops", "1", "--out", str(tmp_path / "adaptive"), "--json")
    assert b.returncode == 0, b.stderr
    ad = json.loads(b.stdout)
    assert set(ad["partitions"]) == set(parts) and ad["valid_pixels"] > 0
    assert ad["ratio"]["field_error"] > 0 and ad["seconds_per_megapixel"]["trace"] > 0
    assert (tmp_path / "adaptive" / "partitions.npz").is_file()
    b = _cli(repo_root, "bench", "adaptive", "--checkpoint", str(root / "train_r"),
             "--scene", str(root / "scenegen" / scenes["slit-room.base"] / "scene.xml"))
    assert b.returncode == 2 and "q.safetensors" in b.stderr
    for stage in ("scenegen", "groundtruth", "train_r", "train_q", "eval"):
        index = json.loads((root / stage / "index.json").read_text())
        assert index["tasks"]
        for tid, folder in index["tasks"].items():
            record = json.loads((root / stage / folder / "task.json").read_text())
            assert record["stage"] == stage and record["task"] == tid
            assert folder == f"{tid}.{task_hash(record)}"
            assert set(record["packages"]) == {"mitsuba", "drjit", "torch", "numpy"}
        assert not any((root / stage / ".work").glob("*")), "work folders outlive their tasks"


def test_cuda_variant_without_gpu_is_a_clear_error(repo_root, mi):
    import drjit as dr

    if dr.has_backend(dr.JitBackend.CUDA):
        pytest.skip("this machine has a CUDA GPU")
    r = _cli(repo_root, "run", "--manifest", "manifests/smoke.yaml", "--variant", "cuda_ad_rgb")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "error: --variant = 'cuda_ad_rgb': no CUDA GPU or driver is available on this machine; "
        "use llvm_ad_rgb"]


def test_libllvm_is_located_at_import(repo_root):
    env = {k: v for k, v in os.environ.items() if k != "DRJIT_LIBLLVM_PATH"}
    code = "import pipeline, os; print(os.environ.get('DRJIT_LIBLLVM_PATH', ''))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       cwd=repo_root, env=env)
    path = r.stdout.strip()
    assert path and os.path.exists(path)
    from pipeline.render.llvm import _version

    assert (_version(path) or 16) >= 16


def test_bench_tracer_prints_json(repo_root):
    r = _cli(repo_root, "bench", "tracer", "--scene", "cornell-box", "--json", "--spp", "1",
             "--repeats", "1", "--max-depth", "3")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for key in ("ours_paths_per_s", "mitsuba_paths_per_s", "ratio"):
        assert out[key] > 0
    assert out["ratio"] == pytest.approx(out["ours_paths_per_s"] / out["mitsuba_paths_per_s"])


def test_bench_bad_scene_is_exit_2(repo_root, tmp_path):
    bad = tmp_path / "broken.xml"
    bad.write_text("<scene version='3.0.0'><shape type='nosuchplugin'/></scene>")
    r = _cli(repo_root, "bench", "tracer", "--scene", str(bad))
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and str(bad) in r.stderr


@pytest.mark.parametrize(("bench", "keys"), [
    ("groundtruth", ("paths_per_s", "mitsuba_paths_per_s", "ratio")),
    ("guided", ("guided_s_per_spp", "path_s_per_spp", "ratio")),
    ("sdtree", ("path_s_per_spp", "path_relvar_per_spp", "no_guide_ratio")),
])
def test_other_benches_print_json(repo_root, bench, keys):
    extra = {"groundtruth": ["--resolution", "16", "--crop", "8"],
             "sdtree": ["--spp", "4", "--passes", "3", "--configs", "learned:3,0.5:0:5:2000",
                        "--repeats", "2"],
             "guided": ["--spp", "4"]}.get(bench, ["--spp", "1"])
    r = _cli(repo_root, "bench", bench, "--scene", "cornell-box", "--json", "--repeats", "1",
             "--max-depth", "3", *extra)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert all(out[k] > 0 for k in keys)
    if bench == "sdtree":
        assert list(out["configs"]) == ["learned:3", "0.5:0:5:2000"]
        for c in out["configs"].values():
            assert c["render_ratio"] > 0 and c["train_ratio"] > 0 and c["relvar_ratio"] > 0


def test_bench_guided_times_the_learned_methods_own_guide(repo_root):
    r = _cli(repo_root, "bench", "guided", "--scene", "cornell-box", "--guide", "learned",
             "--width", "16", "--spp", "4", "--repeats", "1", "--max-depth", "3", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["guide"] == "learned" and out["image"] == [16, 16] and out["coherent"] is True
    assert out["field_s"] > 0 and 0 <= out["alpha_mean"] <= 0.5 and out["leaves"] == 256
    assert out["checkpoint"].endswith("cpu")
    for k in ("ratio", "unguided_ratio", "render_ratio"):
        assert out[k] > 0
    assert set(out["fixed_s"]) == {"guided", "unguided", "path"}


@pytest.mark.parametrize("configs", ["learned:3:11", "0.5:3:6:0", "1.0:3", "x:3", "0.5:-1",
                                     "learned:3:6:100:9", ""])
def test_bench_sdtree_bad_configs_are_one_line_errors(configs):
    from pipeline.bench.sdtree import parse_configs
    from pipeline.errors import InputError

    with pytest.raises(InputError, match="--configs"):
        parse_configs(configs)


def test_bench_sdtree_configs_parse():
    from pipeline.bench.sdtree import Config, parse_configs

    got = parse_configs("learned:3, 0.25:0:8:1000,0.5")
    assert got == [Config("learned", 3), Config("0.25", 0, 8, 1000.0), Config("0.5", 3)]
    assert [c.key for c in got] == ["learned:3", "0.25:0:8:1000", "0.5:3"]


def test_bench_learned_cost_prints_each_width_against_path(repo_root):
    r = _cli(repo_root, "bench", "learned-cost", "--scene", "cornell-box", "--widths", "12,20",
             "--repeats", "1", "--max-depth", "3", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    rows = out["widths"]
    assert [x["width"] for x in rows] == [12, 20] and [x["pixels"] for x in rows] == [144, 400]
    for x in rows:
        parts = [x[k] for k in ("features", "trace", "q", "r", "other")]
        assert all(p >= 0 for p in parts) and x["trace"] > 0 and x["q"] > 0 and x["r"] > 0
        assert x["total_s"] == pytest.approx(sum(parts), rel=1e-6)
        assert x["s_per_mp"] == pytest.approx(x["total_s"] / x["pixels"] * 1e6)
        assert x["rays_per_px"] > 0 and x["path_spp"] >= x["rays_per_px"]
        assert x["path_s"] > 0 and x["ratio"] == pytest.approx(x["total_s"] / x["path_s"])
        assert x["field_bytes_per_px"] > 0 and x["peak_rss_mb"] > 0
    assert out["ratio"] == rows[-1]["ratio"]


@pytest.mark.parametrize("widths", ["12,x", "", "2"])
def test_bench_learned_cost_bad_widths_are_exit_2(repo_root, widths):
    r = _cli(repo_root, "bench", "learned-cost", "--scene", "cornell-box", "--widths", widths)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "--widths" in r.stderr


@pytest.mark.parametrize(("args", "line"), [
    (["--address", "auto"], "error: --address needs --executor ray"),
    (["--threads", "0"], "error: --threads = 0: expected 1 or more"),
    (["--train-processes", "0"], "error: --train-processes = 0: expected 1 or more")])
def test_executor_options_are_checked_before_any_work(repo_root, tmp_path, args, line):
    r = _cli(repo_root, "scenegen", "--manifest", "manifests/smoke.yaml", "--out",
             str(tmp_path / "o"), *args)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [line]
    assert not (tmp_path / "o").exists()
