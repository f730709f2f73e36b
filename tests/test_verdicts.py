"""Verdicts that cannot be won on a technicality (issue 25, item 4).

1. Table III is judged on a threshold-free score (GP at 50 % recall, else best F1) with a paired
   bootstrap over images of the difference DN - no-DN (`core.bootstrap`);
2. an arm that predicts nothing is "not comparable", never behind;
3. no t interval over fewer than 5 values;
4. intervals of a positive error or of a rate stay inside their range.

Every expected value is computed here by hand from the tiny synthetic sets, not read from the code.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from adapgrasp_lite.core import bootstrap, intervals as ci, metrics


# --- helpers ------------------------------------------------------------------------------------
def counts(rows, thresholds=(0.0,)):
    """image_counts-like dict from per-image (kept, correct, covered, n_gt), the same at every threshold."""
    t = np.asarray(thresholds, float)
    a = np.asarray(rows, dtype=np.int64)
    rep = lambda col: np.repeat(a[:, col][:, None], len(t), axis=1)
    return {"thresholds": t, "kept": rep(0), "correct": rep(1), "covered": rep(2), "n_gt": a[:, 3]}


# --- 1. the paired bootstrap ---------------------------------------------------------------------
def test_paired_bootstrap_of_two_images_has_the_hand_computed_interval():
    # Image 0: A 2 of 2 correct, B 1 of 2; image 1: A 1 of 2, B 2 of 2; every gt covered (recall 1).
    # A resample of 2 images is {0,0} (p 1/4): A - B = 1 - 0.5; {1,1} (1/4): 0.5 - 1; {0,1} (1/2): 0.
    # The 2.5 % and 97.5 % percentiles fall inside the outer quarters: exactly -0.5 and +0.5.
    a = counts([(2, 2, 1, 1), (2, 1, 1, 1)])
    b = counts([(2, 1, 1, 1), (2, 2, 1, 1)])
    d = bootstrap.paired_difference([a], [b], resamples=400, seed=3)
    g = d["scores"]["gp_at_recall50"]
    assert (g["a"], g["b"], g["value"]) == pytest.approx((0.75, 0.75, 0.0))
    assert (g["lo"], g["hi"]) == pytest.approx((-0.5, 0.5)) and g["undefined"] == 0
    assert ci.verdict(g["lo"], g["hi"]) == ci.INCONCLUSIVE
    assert d["images"] == 2 and d["resamples"] == 400 and d["seed"] == 3
    assert bootstrap.paired_difference([a], [b], resamples=400, seed=3) == d   # a fixed seed repeats


def test_the_bootstrap_is_paired_the_same_images_for_both_arms():
    # A has one correct prediction more than B on every image (of 4 kept): A - B = 1/4 on any
    # resample of the same images, so the paired interval is [0.25, 0.25]. Resampled apart, A
    # alone spans 0.5..1 and B 0.25..0.75: an unpaired interval would hold zero.
    a = counts([(4, 4, 1, 1), (4, 2, 1, 1)])
    b = counts([(4, 3, 1, 1), (4, 1, 1, 1)])
    g = bootstrap.paired_difference([a], [b], resamples=300)["scores"]["gp_at_recall50"]
    assert (g["value"], g["lo"], g["hi"]) == pytest.approx((0.25, 0.25, 0.25))
    assert ci.verdict(g["lo"], g["hi"]) == ci.SUPPORTED
    w = bootstrap.resample_weights(2, 300, bootstrap.SEED)
    alone = (w @ a["correct"][:, 0]) / (w @ a["kept"][:, 0])
    assert alone.min() == 0.5 and alone.max() == 1.0   # the arm's own spread, which pairing cancels


def test_resample_weights_draw_n_images_with_replacement():
    w = bootstrap.resample_weights(7, 50, seed=1)
    assert w.shape == (50, 7) and (w.sum(axis=1) == 7).all() and (w >= 0).all()
    assert not (w == 1).all()   # with replacement: some image is drawn twice somewhere
    with pytest.raises(ValueError, match="needs images"):
        bootstrap.resample_weights(0, 10)


def test_scores_from_counts_are_the_pr_curves_on_the_whole_set():
    # geometric predictions near labelled grasps, scored at random: summed per-image counts give
    # metrics.pr_curve, and the scores precision_at_recall and best_f1 of it
    rng = np.random.default_rng(1)
    preds, gts = [], []
    for _ in range(9):
        m = int(rng.integers(1, 4))
        g = np.column_stack([rng.uniform(60, 200, m), rng.uniform(60, 200, m), np.full(m, 40.0), np.full(m, 20.0),
                             np.zeros(m), np.full(m, 30.0), np.full(m, 0.5)])
        p = np.repeat(g, 3, axis=0)
        p[:, 0] += rng.normal(0, 25, len(p))
        preds.append({"grasps": p, "scores": rng.uniform(0, 1, len(p))})
        gts.append(g)
    t = np.round(np.linspace(0, 1, 101), 2)
    c = metrics.image_counts(preds, gts, t)
    curve = metrics.pr_curve(preds, gts, thresholds=t)
    with np.errstate(invalid="ignore"):
        assert np.allclose(c["correct"].sum(0) / c["kept"].sum(0), curve["precision"], equal_nan=True)
    assert np.allclose(c["covered"].sum(0) / c["n_gt"].sum(), curve["recall"])
    s = bootstrap.curve_scores(c["kept"].sum(0), c["correct"].sum(0), c["covered"].sum(0), c["n_gt"].sum(), t)
    assert float(s["gp_at_recall50"]) == pytest.approx(metrics.precision_at_recall(curve, 0.5))
    assert float(s["best_f1"]) == pytest.approx(metrics.best_f1(curve))
    assert 0 < float(s["best_f1"]) < 1   # the set is neither all right nor all wrong
    back = metrics.decode_image_counts(json.loads(json.dumps(metrics.encode_image_counts(c))))
    assert all(np.array_equal(back[k], c[k]) for k in ("kept", "correct", "covered", "n_gt"))


def test_gp_at_recall50_is_undefined_where_recall_never_reaches_half():
    # 1 of 4 ground truths covered: recall 0.25 at every threshold -> no GP at 50 % recall;
    # best F1 = 2 * (1/2) * (1/4) / (3/4) = 1/3
    s = bootstrap.curve_scores([2], [1], [1], 4, [0.0])
    assert math.isnan(float(s["gp_at_recall50"])) and float(s["best_f1"]) == pytest.approx(1 / 3)
    # kept but none correct: F1 0 (nothing right), not undefined; nothing kept: undefined
    assert float(bootstrap.curve_scores([3], [0], [0], 2, [0.0])["best_f1"]) == 0.0
    assert math.isnan(float(bootstrap.curve_scores([0], [0], [0], 2, [0.0])["best_f1"]))


def test_evaluate_writes_per_image_counts_that_sum_to_its_pr_curve(tmp_path):
    import tiny_detector
    from adapgrasp_lite.training import evaluate

    data = tiny_detector.write_dataset(tmp_path / "d", counts={"train": 1, "val": 1, "test": 3})
    det = tiny_detector.build({})
    res = evaluate.evaluate(det, data, "test", per_image=True)
    c = metrics.decode_image_counts(res["per_image"])
    assert c["kept"].shape == (3, len(evaluate.PR_THRESHOLDS)) and c["kept"][:, 0].sum() == res["n_pred"]
    recall = np.array(res["pr_curve"]["recall"], float)
    assert np.allclose(c["covered"].sum(0) / c["n_gt"].sum(), recall)
    assert c["n_gt"].sum() == res["n_gt"]


# --- 1 and 2 through the report ------------------------------------------------------------------
def _per_image(rows, n_thresholds=3):
    return metrics.encode_image_counts(counts(rows, np.linspace(0, 1, n_thresholds)))


def _arm(rows, gp_at_half=None):
    """A Table III arm whose one run has per-image counts `rows`; GP at 0.5 as given (None: keeps nothing)."""
    return {"ours": {"gp": {"mean": gp_at_half, "n": int(gp_at_half is not None)}, "fw_mre": {"mean": None, "n": 0}},
            "paper": {}, "runs": [{"metrics": {"top1": 0.5}, "counts": {}, "per_image": _per_image(rows)}]}


def _table3(project, arms_by_epoch):
    from adapgrasp_lite.experiments import reproduce

    rows = []
    for e, (dn, no) in enumerate(arms_by_epoch, 1):
        r = {"epoch": e, "epochs": len(arms_by_epoch), "paper_epoch": 10 * e, "fraction": e / len(arms_by_epoch),
             "dn": dn, "no_dn": no}
        r["dn_vs_no_dn"] = reproduce.arm_comparison(r, resamples=500)
        rows.append(r)
    res = {"table": "table3", "profile": "book", "units": {}, "rows": rows, "title": "T3", "seeds": [0],
           "provenance": {"command": "adapgrasp reproduce table3", "git_commit": "abc", "checkpoints": {},
                          "date": "d", "wall_time_s": 1.0}}
    f = project / "results" / "book" / "table3.json"
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text(json.dumps(res))
    return res


def _dn_claim():
    from adapgrasp_lite.book import report

    c = next(c for c in report.build("book")["claims"] if c["id"] == "adapgrasp/table3/dn-speeds-convergence")
    return c["verdict"], c["evidence"]


@pytest.fixture
def project(tmp_path, monkeypatch):
    (tmp_path / "pyproject.toml").write_text("")
    monkeypatch.setenv("ADAPGRASP_HOME", str(tmp_path))
    return tmp_path


GOOD = [(4, 3, 2, 2)] * 12   # per image: 4 kept, 3 correct, both ground truths covered
POOR = [(4, 1, 1, 2)] * 12   # 1 correct of 4, half the ground truths covered


def test_table3_claim_judged_threshold_free_by_a_paired_bootstrap(project):
    from adapgrasp_lite.experiments import reproduce

    # DN 3/4 vs no-DN 1/4 at 50 % recall on every image: +50 points in every resample
    res = _table3(project, [(_arm(GOOD, 75.0), _arm(POOR, 25.0))])
    v, ev = _dn_claim()
    assert v == "supported" and "GP at 50 % recall with 75.0 vs without 25.0" in ev and "+50.0" in ev
    assert "500 resamples, seed 0" in ev and "12 test images" in ev
    assert "| +50.0 [+50.0, +50.0] |" in reproduce.to_markdown(res)
    _table3(project, [(_arm(POOR, 25.0), _arm(GOOD, 75.0))])
    assert _dn_claim()[0] == "contradicted"


def test_no_dn_keeping_nothing_at_half_no_longer_wins_the_claim(project):
    # The technicality of the issue: the no-DN arm scores low, so it keeps nothing at 0.5 (GP n/a),
    # but below 0.5 its predictions are as good as DN's. Threshold-free they tie: inconclusive.
    same = [(4, 2, 2, 2), (4, 3, 2, 2), (4, 1, 1, 2), (4, 2, 1, 2)] * 3
    _table3(project, [(_arm(same, 50.0), _arm(same, None))])
    v, ev = _dn_claim()
    assert v == "inconclusive" and "difference +0.0" in ev


def test_an_arm_that_predicts_nothing_is_not_comparable(project):
    from adapgrasp_lite.experiments import reproduce

    nothing = [(0, 0, 0, 2)] * 12
    res = _table3(project, [(_arm(GOOD, 75.0), _arm(nothing)), (_arm(GOOD, 75.0), _arm(POOR, 25.0))])
    v, ev = _dn_claim()
    assert v == "not comparable" and "epoch 1: the arm without DN predicts nothing (not comparable)" in ev
    assert "not comparable (NO-DN predicts nothing)" in reproduce.to_markdown(res)
    _table3(project, [(_arm(nothing), _arm(GOOD, 75.0))])
    assert _dn_claim() == ("not comparable", "epoch 1: the DN arm predicts nothing (not comparable)")
    # one snapshot not comparable and another clearly contradicting: contradicted ("at every snapshot")
    _table3(project, [(_arm(GOOD, 75.0), _arm(nothing)), (_arm(POOR, 25.0), _arm(GOOD, 75.0))])
    assert _dn_claim()[0] == "contradicted"


def test_results_without_per_image_counts_name_the_command_that_regenerates_them(project):
    from adapgrasp_lite.experiments import reproduce

    res = _table3(project, [(_arm(GOOD, 75.0), _arm(POOR, 25.0))])
    for arm in ("dn", "no_dn"):
        del res["rows"][0][arm]["runs"][0]["per_image"]
    res["rows"][0]["dn_vs_no_dn"] = reproduce.arm_comparison(res["rows"][0])
    assert res["rows"][0]["dn_vs_no_dn"] == {"computed": False}
    del res["rows"][0]["dn_vs_no_dn"]           # a results file of the committed kind
    (project / "results" / "book" / "table3.json").write_text(json.dumps(res))
    v, ev = _dn_claim()
    assert v == "not comparable"
    assert ev == ("per-image scores not computed (the results file predates them); regenerate with "
                  "`adapgrasp reproduce table3 --profile book`")
    assert "| not computed |" in reproduce.to_markdown(res)


def test_a_model_without_a_value_is_not_comparable_not_left_out(project):
    from adapgrasp_lite.book import report, report_claims

    def method(name, gp, k, n):
        return {"method": name, "paper": {"gp": 1.0}, "ours": {"gp": {"mean": gp, "std": None, "n": int(gp is not None)}},
                "runs": [{"metrics": {}, "counts": {"n_correct": k, "n_kept": n}}]}

    rows = [method("GG-CNN-M", None, 0, 0), method("GR-CNN-M", 10.0, 10, 100), method("AdapGraspNet", 60.0, 60, 100)]
    f = project / "results" / "book" / "table2.json"
    f.parent.mkdir(parents=True)
    f.write_text(json.dumps({"table": "table2", "units": {}, "rows": rows, "provenance": {}}))
    c = next(c for c in report.build("book")["claims"] if c["id"] == "adapgrasp/table2/highest-gp")
    assert c["verdict"] == "not comparable" and "GG-CNN-M has no value: not comparable" in c["evidence"]
    assert report_claims.combine([ci.SUPPORTED, report_claims.NOT_COMPARABLE]) == report_claims.NOT_COMPARABLE
    assert report_claims.combine([ci.CONTRADICTED, report_claims.NOT_COMPARABLE]) == ci.CONTRADICTED
    assert report_claims.combine([ci.SUPPORTED, ci.SUPPORTED]) == ci.SUPPORTED
    assert report_claims.combine([]) == report_claims.NOT_COMPARABLE


# --- 3. no t interval for n < 5 ------------------------------------------------------------------
def test_no_t_interval_below_five_values():
    from scipy.stats import t

    assert ci.MIN_T_N == 5
    for n in (2, 3, 4):
        assert all(math.isnan(v) for v in ci.mean_interval(10.0, 2.0, n))
        assert all(math.isnan(v) for v in ci.positive_mean_interval(10.0, 2.0, n))
        assert all(math.isnan(v) for v in ci.rate_mean_interval(50.0, 2.0, n))
        d = ci.mean_difference(5.0, 1.0, n, 4.0, 1.0, 10)
        assert d["value"] == 1.0 and math.isnan(d["lo"]) and math.isnan(d["hi"])
        assert ci.too_few(n)
    assert not ci.too_few(5) and not ci.too_few(None) and not ci.too_few(0)
    h = t.ppf(0.975, 4) * 2.0 / math.sqrt(5)
    assert ci.mean_interval(10.0, 2.0, 5) == pytest.approx((10 - h, 10 + h))


def test_reproduce_and_report_print_n_too_small(project):
    from adapgrasp_lite.book import report
    from adapgrasp_lite.experiments import reproduce

    # DN's epoch-14 row of the committed Table III: FW-MRE over 2 correct predictions
    run = {"counts": {"fw_mre_std": 0.1328, "n_correct": 2, "n_kept": 8}, "metrics": {}}
    summary = {"mean": 11.5, "std": None, "n": 1}
    iv, n = reproduce.metric_interval([run], "fw_mre", summary)
    assert n == 2 and all(math.isnan(v) for v in iv)
    row = {"runs": [run], "ours": {"fw_mre": summary}}
    assert reproduce._cell_interval(row, "fw_mre") == "11.50 [n too small: 2]"
    # two seeds: no t interval over the seeds either
    iv, n = reproduce.metric_interval([run, run], "gp", {"mean": 30.0, "std": 2.0, "n": 2})
    assert n == 2 and all(math.isnan(v) for v in iv)
    # the report's number keeps no bounds and says why
    f = project / "results" / "book" / "table1.json"
    f.parent.mkdir(parents=True)
    f.write_text(json.dumps({"table": "table1", "units": {}, "provenance": {}, "rows": [
        {"method": "AdapGraspNet", "paper": {"fw_mre": 7.07, "fw_mae": 2.72}, "runs": [run],
         "ours": {"fw_mre": summary, "fw_mae": {"mean": 2.0, "std": None, "n": 1}}}]}))
    r = report.build("book")
    num = next(x for x in r["numbers"] if x["id"] == "AdapGrasp Table I/AdapGraspNet/FW-MRE (%)")
    assert num["ours_lo"] is None and num["ours_hi"] is None and num["n_counted"] == 2
    assert "| n too small (2) |" in report.numbers_markdown(r, "AdapGrasp Table I")


# --- 4. intervals stay inside their range -------------------------------------------------------
def test_skewed_positive_error_keeps_a_positive_interval():
    from scipy.stats import t

    # TF-Grasp-M's FW-MRE in the committed Table I: 635.19 % with sd 1015.14 % over 7 correct
    # predictions; the plain t interval is [-303.7, 1574.0], below zero for a relative error
    m, s, n = 635.1944355319631, 1015.1364156047437, 7
    lo_t, _ = ci.mean_interval(m, s, n)
    assert lo_t == pytest.approx(-303.65, abs=0.01)
    lo, hi = ci.positive_mean_interval(m, s, n)
    f = math.exp(t.ppf(0.975, n - 1) * s / (m * math.sqrt(n)))       # by hand: exp(+-t s / (m sqrt n))
    assert (lo, hi) == pytest.approx((m / f, m * f))
    assert 0 < lo < m < hi
    # through reproduce.metric_interval, from the run's counts (fw_mre_std is a fraction)
    run = {"counts": {"fw_mre_std": s / 100, "n_correct": n}, "metrics": {}}
    iv, counted = reproduce_interval(run, m)
    assert counted == 7 and iv == pytest.approx((lo, hi))
    # a skewed positive sample (lognormal): the interval is positive and holds the sample mean
    x = np.random.default_rng(0).lognormal(0.0, 1.5, size=12)
    lo, hi = ci.positive_mean_interval(float(x.mean()), float(x.std(ddof=1)), len(x))
    assert 0 < lo < x.mean() < hi
    assert ci.mean_interval(float(x.mean()), float(x.std(ddof=1)), len(x))[0] < lo   # t reaches lower
    assert ci.positive_mean_interval(0.0, 0.0, 6) == (0.0, 0.0)                      # every error 0


def reproduce_interval(run, mean):
    from adapgrasp_lite.experiments import reproduce

    return reproduce.metric_interval([run], "fw_mre", {"mean": mean, "std": None, "n": 1})


def test_rate_over_seeds_stays_inside_0_100():
    from adapgrasp_lite.experiments import reproduce

    # GP 98 % +- 3 over 5 seeds: the t interval passes 100, the logit one does not
    assert ci.mean_interval(98.0, 3.0, 5)[1] > 100
    lo, hi = ci.rate_mean_interval(98.0, 3.0, 5)
    assert 0 < lo < 98.0 < hi < 100
    # by hand on the logit scale: logit(0.98) +- t(0.975, 4) * 0.03 / (0.98 * 0.02 * sqrt(5))
    from scipy.stats import t

    c, h = math.log(0.98 / 0.02), t.ppf(0.975, 4) * 0.03 / (0.98 * 0.02 * math.sqrt(5))
    assert (lo, hi) == pytest.approx((100 / (1 + math.exp(-(c - h))), 100 / (1 + math.exp(-(c + h)))))
    iv, n = reproduce.metric_interval([{}] * 5, "gp", {"mean": 98.0, "std": 3.0, "n": 5})
    assert n == 5 and iv == pytest.approx((lo, hi))
    iv, _ = reproduce.metric_interval([{}] * 5, "fw_mae", {"mean": 3.0, "std": 4.0, "n": 5})
    assert iv[0] > 0


def test_error_ratio_interval_is_positive_and_judges_lowest_error(project):
    from scipy.stats import t

    from adapgrasp_lite.book import report

    # TF-Grasp-M against AdapGraspNet, FW-MRE of the committed Table I: 635.19 % (sd 1015.14, n 7)
    # vs 12.22 % (sd 28.16, n 147). By hand: log ratio +- t(dof) sqrt(a + b), Welch's dof
    m1, s1, n1, m2, s2, n2 = 635.1944, 1015.1364, 7, 12.2186, 28.159, 147
    a, b = (s1 / m1) ** 2 / n1, (s2 / m2) ** 2 / n2
    dof = (a + b) ** 2 / (a * a / (n1 - 1) + b * b / (n2 - 1))
    f = math.exp(t.ppf(0.975, dof) * math.sqrt(a + b))
    d = ci.positive_mean_ratio(m1, s1, n1, m2, s2, n2)
    assert d["ratio"] and (d["value"], d["lo"], d["hi"]) == pytest.approx((m1 / m2, m1 / m2 / f, m1 / m2 * f))
    assert d["lo"] > 1          # the Welch difference's interval, [-315.9, +1561.8], held zero
    assert ci.mean_difference(m1, s1, n1, m2, s2, n2)["lo"] < 0
    assert math.isnan(ci.positive_mean_ratio(m1, s1, 4, m2, s2, n2)["lo"])   # n < 5: none
    # through the report: AdapGraspNet's FW-MAE a third of GR-CNN-M's, 100 correct each
    rows = [{"method": name, "paper": {"fw_mae": 1.0, "fw_mre": 1.0},
             "ours": {"fw_mae": {"mean": mae, "std": None, "n": 1}, "fw_mre": {"mean": mre, "std": None, "n": 1}},
             "runs": [{"metrics": {}, "counts": {"fw_mae_std": 1.0, "fw_mre_std": 0.3, "n_correct": 100}}]}
            for name, mae, mre in (("GR-CNN-M", 6.0, 40.0), ("AdapGraspNet", 2.0, 38.0))]
    f = project / "results" / "book" / "table1.json"
    f.parent.mkdir(parents=True)
    f.write_text(json.dumps({"table": "table1", "units": {}, "rows": rows, "provenance": {}}))
    claims = {c["id"]: c for c in report.build("book")["claims"]}
    mae = claims["adapgrasp/table1/lowest-fw-mae"]
    assert mae["verdict"] == "supported" and "its FW-MAE is x3.00 [" in mae["evidence"]
    assert claims["adapgrasp/table1/lowest-fw-mre"]["verdict"] == "inconclusive"   # 40 vs 38, sd 30


@pytest.mark.slow  # trains the two tiny arms: about a minute on 2 busy cores
def test_reproduce_table3_keeps_per_image_counts_and_the_paired_comparison(tmp_path, monkeypatch):
    """Smoke profile, tiny detector: the written Table III carries each run's per-image counts, and
    each row the bootstrap of DN - no-DN (or says an arm predicts nothing); strict JSON (no NaN)."""
    import torch

    import tiny_detector
    from adapgrasp_lite.experiments import reproduce
    from adapgrasp_lite.models import registry
    from adapgrasp_lite.training import artifacts

    monkeypatch.setenv("ADAPGRASP_HOME", str(tmp_path))
    data = tiny_detector.write_dataset(tmp_path / "tiny", counts={"train": 4, "val": 2, "test": 3})
    monkeypatch.setattr(artifacts, "ensure_dataset", lambda profile, workers=None, progress=True: data)
    monkeypatch.setitem(registry.DETECTORS, "adapgrasp", tiny_detector.build)
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        res = reproduce.run("table3", "smoke", seeds=1, progress=False)["table3"]
    finally:
        torch.set_num_threads(n)
    f = reproduce.results_dir("smoke") / "table3.json"
    def no_constant(c):
        raise AssertionError(f"{f.name} holds {c}: not valid JSON")

    on_disk = json.loads(f.read_text(), parse_constant=no_constant)
    for row in on_disk["rows"]:
        for arm in ("dn", "no_dn"):
            c = metrics.decode_image_counts(row[arm]["runs"][0]["per_image"])
            assert c["kept"].shape[0] == 3 and c["n_gt"].sum() > 0
        cmp = row["dn_vs_no_dn"]
        assert cmp["computed"] is True
        if not any(cmp["predicts_nothing"].values()):
            assert cmp["images"] == 3 and cmp["resamples"] == bootstrap.RESAMPLES and cmp["seed"] == bootstrap.SEED
    assert "DN − no-DN, " in reproduce.to_markdown(res) and "resamples, seed" in reproduce.to_markdown(res)


def test_a_snapshot_a_run_did_not_keep_is_left_out_of_the_claim_and_named(project):
    """A run trained across sessions may lack early snapshots (their rows n/a): the claim is judged
    on the snapshots both arms kept, and says which epochs it could not judge."""
    res = _table3(project, [(_arm(GOOD, 75.0), _arm(POOR, 25.0)), (_arm(GOOD, 75.0), _arm(POOR, 25.0))])
    empty = {"ours": {}, "paper": {}, "runs": []}
    res["rows"][0].update(dn=empty, no_dn=empty, not_kept=["runs/book/adapgrasp/checkpoint_epoch01.pt"],
                          dn_vs_no_dn={"computed": False})
    (project / "results" / "book" / "table3.json").write_text(json.dumps(res))
    v, ev = _dn_claim()
    assert v == "supported" and ev.startswith("epoch 2:") and ev.endswith("epochs 1 not judged (a snapshot was not kept)")
    res["rows"][1].update(not_kept=["runs/book/adapgrasp_nodn/checkpoint_epoch02.pt"])
    (project / "results" / "book" / "table3.json").write_text(json.dumps(res))
    assert _dn_claim() == ("not comparable", "no snapshot kept by both arms (epochs [1, 2] not kept)")
