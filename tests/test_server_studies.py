"""`serve` lists studies beside runs and shows a study's report: the index's study table, the
study page (study.md as an HTML table, its plots inline and served), a study without a report
yet, and the same safety as for runs (text escaped, images and files only from inside the
study's folder, symlinks out not listed). Every server a test starts is stopped."""

from __future__ import annotations

import http.client
import json

import pytest
from test_study_analysis import synthetic_table, write_study
from viz_fixtures import serving, write_run_folder

from adaptive_tracking.viz import study_page


def get(server, path: str):
    host, port = server.server_address[:2]
    connection = http.client.HTTPConnection(host, port, timeout=10)
    try:
        connection.request("GET", path)
        response = connection.getresponse()
        return response.status, dict(response.getheaders()), response.read()
    finally:
        connection.close()


@pytest.fixture
def served(tmp_path):
    from adaptive_tracking.study import report

    root = tmp_path / "served"
    write_run_folder(root / "runs" / "one", metrics={"controller": "abttc",
                                                    "rms_error_tail": 0.00031})
    report.report(write_study(root / "studies" / "tiny", synthetic_table()))
    (root / "studies" / "fresh").mkdir()
    (root / "studies" / "fresh" / "study.json").write_text(json.dumps({"name": "fresh"}))
    return root


def test_the_index_lists_studies_beside_runs(served):
    with serving(served) as server:
        status, _, body = get(server, "/")
    page = body.decode()
    assert status == 200
    assert "<h2>Studies</h2>" in page and "<h2>Runs</h2>" in page
    assert 'href="/studies/tiny/"' in page and "<td>tiny</td>" in page
    assert "9 case(s): 7 ok, 1 diverged, 1 error" in page
    assert 'href="/studies/fresh/"' in page and "no report yet" in page
    assert 'href="/runs/one/"' in page and "0.31 mm" in page  # the runs, as before
    # a study's case files are not searched for runs or studies
    assert [s.path for s in study_page.find_studies(served)] == ["studies/fresh", "studies/tiny"]


def test_a_study_page_shows_its_report_and_plots(served):
    with serving(served) as server:
        status, _, body = get(server, "/studies/tiny")
        assert status == 301  # to the folder's URL, so the report's relative links work
        status, headers, body = get(server, "/studies/tiny/")
        assert status == 200 and headers["Content-Type"].startswith("text/html")
        page = body.decode()
        assert "<h1>Study: tiny</h1>" in page and "<h2>Per cell</h2>" in page
        # the summary table as HTML, the hand-computed ABTTC cell of test_study_analysis
        assert ("<tr><td>r1</td><td>ABTTC</td><td>4</td><td>50 % (2/4)</td><td>0.8</td>"
                "<td>2.78</td>") in page
        assert "<td>3 pair(s): too few for an interval</td>" in page
        for plot in ("tail_error_box.png", "tail_error_cdf.png"):
            assert f'<img src="{plot}"' in page
            status, headers, png = get(server, f"/studies/tiny/{plot}")
            assert status == 200 and headers["Content-Type"] == "image/png"
            assert png.startswith(b"\x89PNG")
        assert 'href="results.parquet"' in page and 'href="study.md"' in page
        status, _, body = get(server, "/studies/fresh/")
        assert status == 200 and b"No report yet" in body and b"study-report" in body


def test_a_study_page_escapes_text_and_shows_only_its_own_files(served, tmp_path):
    secret = tmp_path / "secret.png"
    secret.write_bytes(b"\x89PNG secret")
    folder = served / "studies" / "tiny"
    (folder / "leak.png").symlink_to(secret)
    (folder / "study.md").write_text(
        "# <script>alert(1)</script>\n\n| a | b |\n|---|---|\n| <b>x</b> | 1 |\n\n"
        "![up](../../secret.png)\n![leak](leak.png)\n![box](tail_error_box.png)\n")
    with serving(served) as server:
        page = get(server, "/studies/tiny/")[2].decode()
        assert "<script>" not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
        assert "<td>&lt;b&gt;x&lt;/b&gt;</td>" in page
        # not rendered (left as text), not listed
        assert 'src="../../secret.png"' not in page and 'src="leak.png"' not in page
        assert 'href="leak.png"' not in page and 'href="../../secret.png"' not in page
        assert '<img src="tail_error_box.png"' in page
        assert get(server, "/studies/tiny/leak.png")[0] == 403


def test_the_study_page_follows_a_rewritten_report(served):
    folder = served / "studies" / "tiny"
    with serving(served) as server:
        assert b"Per cell" in get(server, "/studies/tiny/")[2]
        (folder / "study.md").write_text("# Study: tiny\n\nrewritten\n")
        page = get(server, "/studies/tiny/")[2]
        assert b"<p>rewritten</p>" in page and b"Per cell" not in page
