"""book.history: what moved between a committed earlier report.csv and this build's report."""
from adapgrasp_lite.book import history, report


def _report(gp, verdict):
    return {"numbers": [{"kind": "number", "id": "T2/AdapGraspNet/GP", "ours": gp, "unit": "%"},
                        {"kind": "number", "id": "T1/AdapGraspNet/FW-MAE", "ours": 2.5, "unit": "px"}],
            "claims": [{"id": "c1", "paper": "T2", "claim": "highest GP", "verdict": verdict, "evidence": "",
                        "results_file": "", "chapter": ""}]}


def _csv(rep, tmp_path):
    p = tmp_path / "report-old.csv"
    p.write_text(report.to_csv(rep))
    return history.read_csv(p)


def test_a_moved_number_and_a_changed_verdict_are_listed_with_both_values(tmp_path):
    before = _csv(_report(31.7, "contradicted"), tmp_path)
    m = history.moved(before, _report(48.2, "inconclusive"))
    assert m["numbers"] == [("T2/AdapGraspNet/GP", "%", 31.7, 48.2)]
    assert m["unchanged"] == 1
    assert m["verdicts"] == [("c1", "highest GP", "contradicted", "inconclusive")]
    text = history.moved_markdown(m, "report-old.csv")
    assert text.startswith("1 numbers moved and 1 did not") and "| T2/AdapGraspNet/GP | 31.7 | 48.2 | % |" in text


def test_nothing_moves_against_itself_and_round_off_is_not_a_move(tmp_path):
    rep = _report(31.7, "supported")
    m = history.moved(_csv(rep, tmp_path), _report(31.7 * (1 + 1e-12), "supported"))
    assert m["numbers"] == [] and m["verdicts"] == [] and m["unchanged"] == 2


def test_new_and_gone_numbers_are_counted(tmp_path):
    before = _csv(_report(31.7, "supported"), tmp_path)
    now = _report(31.7, "supported")
    now["numbers"][1]["id"] = "T1/AdapGraspNet/FW-MRE"
    m = history.moved(before, now)
    assert m["new"] == ["T1/AdapGraspNet/FW-MRE"] and m["gone"] == ["T1/AdapGraspNet/FW-MAE"]
