"""The contact-map planners' speed-ups keep their numbers: the DGCNN's factored first layer
and shared graph, the decoder's one LayerNorm per Phi, the give-up rule of the candidate
loop, and the paired re-planning of a committed run (``benchmarks/rescoring/replan.py``)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from cotograsp_gym import planners
from cotograsp_gym.planners.pipeline.nets import AdaLNDecoder, StaticGraphDGCNN
from cotograsp_gym.planners.pipeline.optimiser import OptimiserConfig
from cotograsp_gym.planners.pipeline.pose_sampling import random_rotations


def _edge_dgcnn(net: StaticGraphDGCNN, x: torch.Tensor) -> torch.Tensor:
    """The DGCNN as first written: the first layer applied to every concat(neighbour, centre) edge."""
    batch, n, c = x.shape
    index = torch.cdist(x, x).topk(min(net.k, n), dim=-1, largest=False).indices
    neighbours = torch.gather(x, 1, index.reshape(batch, -1, 1).expand(-1, -1, c)).reshape(batch, n, -1, c)
    h = torch.cat([neighbours, x[:, :, None].expand_as(neighbours)], dim=-1)
    per_point = []
    for layer in net.layers:
        h = F.leaky_relu(net._bn(layer["bn"], layer["lin"](h)), 0.2)
        per_point.append(h.max(dim=2).values)
    global_feature = per_point[-1].mean(dim=1, keepdim=True).expand(-1, n, -1)
    return F.leaky_relu(net._bn(net.fuse_bn, net.fuse(torch.cat(per_point + [global_feature], dim=-1))), 0.2)


def _surface(n=96, seed=0):
    rng = np.random.default_rng(seed)
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return normals * rng.uniform(0.02, 0.05, size=(n, 1)), normals


def _posed(points, normals, rotations, translations):
    """(K, N, 6) the surface under K rigid motions, normals rotated and flipped (as palm_frame_surface)."""
    local = np.einsum("kji,kmj->kmi", rotations, points[None] - translations[:, None])
    inward = -np.einsum("kji,mj->kmi", rotations, normals)
    return torch.as_tensor(np.concatenate([local, inward], axis=-1), dtype=torch.float32)


@pytest.mark.parametrize("mode", ["train", "eval"])
def test_factored_first_layer_equals_the_edge_formulation(mode):
    torch.manual_seed(0)
    net = StaticGraphDGCNN(widths=(8, 8, 16), out_dim=12, k=6)
    getattr(net, mode)()
    x = torch.randn(3, 40, 6)
    torch.testing.assert_close(net(x), _edge_dgcnn(net, x), rtol=1e-5, atol=1e-5)


def test_the_graph_is_the_same_in_every_palm_frame_and_sharing_it_changes_nothing():
    torch.manual_seed(1)
    net = StaticGraphDGCNN(widths=(8, 8, 16), out_dim=12, k=6).eval()
    points, normals = _surface()
    rng = np.random.default_rng(2)
    x = _posed(points, normals, random_rotations(5, rng), rng.normal(scale=0.1, size=(5, 3)))
    graphs = net.graph(x)
    for row in graphs[1:]:
        assert torch.equal(row.sort(dim=-1).values, graphs[0].sort(dim=-1).values)
    with torch.no_grad():
        torch.testing.assert_close(net(x, net.graph(x[:1])), net(x), rtol=1e-6, atol=1e-6)


def test_repeated_decoding_equals_decoding_each_copy():
    torch.manual_seed(3)
    decoder = AdaLNDecoder(dim=16, latent=4, hidden=8, classes=5)
    phi, z = torch.randn(3, 10, 16), torch.randn(3 * 4, 4)
    torch.testing.assert_close(decoder.forward_repeated(phi, z), decoder(phi.repeat_interleave(4, dim=0), z))
    with pytest.raises(ValueError, match="multiple"):
        decoder.forward_repeated(phi, torch.randn(7, 4))


def test_predict_labels_with_one_shared_graph_gives_the_same_maps():
    planner = planners.make("cotograsp", hand="shadow")
    points, normals = _surface(planner.model.config.n_input_points, seed=4)
    rng = np.random.default_rng(5)
    x = _posed(points, normals, random_rotations(6, rng), rng.normal(scale=0.05, size=(6, 3))).numpy()
    shared = planner.predict_labels(x, 3, torch.Generator().manual_seed(0), same_points=True)
    alone = planner.predict_labels(x, 3, torch.Generator().manual_seed(0))
    assert shared.shape == (6, planner.z_samples, planner.model.config.n_workspace)
    assert (shared == alone).mean() > 0.999  # float rounding may flip a background-threshold tie


def _sphere_obs(topology_index: int):
    points, normals = _surface(1024, seed=6)
    points = normals * 0.035
    return {"points": points, "normals": normals, "topology_index": topology_index, "extent": np.full(3, 0.035)}


def test_give_up_rounds_stops_a_template_that_never_passes():
    """Every candidate fails the checks (``accept`` patched): the default resamples up to
    ``max_rounds``; ``give_up_rounds=2`` stops after two rounds and answers with a fallback."""
    cheap = OptimiserConfig(iterations=2)
    base = planners.make("cotograsp", hand="shadow", max_rounds=5, optimiser=cheap, verify_candidates=1)
    early = planners.make("cotograsp", hand="shadow", max_rounds=5, optimiser=cheap, verify_candidates=1, give_up_rounds=2)
    never = lambda *args, **kwargs: (False, 3)  # noqa: E731 - every candidate fails the checks
    base.accept = early.accept = never
    obs = _sphere_obs(planners.make("cotograsp", hand="shadow").hand.library_index["m21"])
    full, stopped = base.plan(obs, n=1, seed=0), early.plan(obs, n=1, seed=0)
    assert full.stats["rounds"] == 5 and not full.stats["gave_up"]
    assert stopped.stats["rounds"] == 2 and stopped.stats["gave_up"] and stopped.stats["fallback"] == 1
    assert len(stopped.grasps) == 1


def test_give_up_rounds_leaves_a_template_that_passes_alone():
    cheap = OptimiserConfig(iterations=2)
    early = planners.make("cotograsp", hand="shadow", max_rounds=5, optimiser=cheap, verify_candidates=1, give_up_rounds=1)
    early.accept = lambda *args, **kwargs: (True, 0)
    result = early.plan(_sphere_obs(3), n=1, seed=0)
    assert result.stats["rounds"] == 1 and result.stats["accepted"] == 1 and not result.stats["gave_up"]


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "3"])
def test_give_up_rounds_must_be_a_positive_integer(bad):
    with pytest.raises(ValueError, match="give_up_rounds"):
        planners.make("cotograsp", hand="shadow", give_up_rounds=bad)


# ------------------------------------------------------------------ paired re-planning

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def cotograsp_run(tmp_path_factory):
    """cotograsp through the harness: one object, two topologies, two attempts."""
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("replan") / "run"
    result = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "run.py"), "--planners", "cotograsp", "--hands", "shadow",
         "--objects", "primitives/box_5cm", "--topologies", "m3,m21", "--attempts", "2", "--no-report", "--out", str(out)],
        capture_output=True, text=True,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return out


def test_replanning_with_no_options_reproduces_the_run_and_a_variant_is_paired(cotograsp_run, tmp_path):
    from cotograsp_gym.benchmarks.harness.run_folder import read_records
    from cotograsp_gym.benchmarks.rescoring import replan

    source = {r["episode_key"].split("|", 1)[1]: r for r in read_records(cotograsp_run)}
    same = tmp_path / "same"
    assert replan.main(["--records", str(cotograsp_run), "--options", "{}", "--name", "cotograsp-again", "--out", str(same)]) == 0
    again = read_records(same)
    assert len(again) == len(source) == 4
    for record in again:
        key = record["episode_key"].split("|", 1)[1]
        assert record["planner"] == "cotograsp-again" and record["episode_key"] == f"cotograsp-again|{key}"
        assert record["seed"] == source[key]["seed"]
        np.testing.assert_allclose(record["grasp"]["joint_angles_rad"], source[key]["grasp"]["joint_angles_rad"], atol=1e-5)
        assert (record["is_success"], record["topology_label"]) == (source[key]["is_success"], source[key]["topology_label"])
    variant = tmp_path / "variant"
    options = '{"give_up_rounds": 1, "verify_candidates": 1}'
    assert replan.main(["--records", str(cotograsp_run), "--options", options, "--name", "cg-v", "--out", str(variant)]) == 0
    assert json.loads((variant / "replan.json").read_text())["options"] == {"give_up_rounds": 1, "verify_candidates": 1}
    assert {r["episode_key"].split("|", 1)[1] for r in read_records(variant)} == set(source)
    with pytest.raises(SystemExit, match="another --out"):
        replan.main(["--records", str(cotograsp_run), "--options", "{}", "--name", "cg-v", "--out", str(variant), "--resume"])
    with pytest.raises(SystemExit):
        replan.main(["--records", str(cotograsp_run), "--options", "{}", "--name", "cg-v", "--out", str(variant)])  # no --resume


@pytest.mark.parametrize("argv, message", [
    (["--options", "{not json"], "not JSON"),
    (["--options", "[1]"], "JSON object"),
    (["--planner", "nope"], "is not one of"),
    (["--every", "0"], "--every"),
    (["--hands", "tripod"], "not one of"),
])
def test_replan_arguments_name_the_bad_value(argv, message, tmp_path, capsys):
    from cotograsp_gym.benchmarks.rescoring import replan

    with pytest.raises(SystemExit):
        replan.parse_args(["--records", str(tmp_path), "--name", "x", "--out", str(tmp_path / "o"), *argv])
    assert message in capsys.readouterr().err
