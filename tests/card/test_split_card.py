"""The dataset card as `stats` prints it: readable widths, the paper's rows, the legends."""

from __future__ import annotations

from t2fpv_bench.card.split_card import (
    CARD_COLUMNS,
    PAPER_TABLE_II,
    PAPER_TABLE_IV,
    TRACKING_COLUMNS,
    card_tables,
)
from t2fpv_bench.raw import FOLDS, SPLITS

#: Widest values a full build gives (univ test: 174,985 detections; 4-digit ID switches).
_SPLIT = {"num_ego": 24334, "num_dets": 174985, "dets_per_ego": 7.191, "det_hist_ade": 0.7,
          "fpv_error_rate": 0.33, "mota": -0.123, "motp": 0.365, "idf1": 0.813,
          "id_switches": 1742, "ap_2d": 95.889, "ap_bev": 5.94, "amota": 0.843, "amotp": 0.598,
          "wrong_identity_share": 0.274, "wrong_source_share": 0.272}
_STATS = {f: {s: dict(_SPLIT) for s in SPLITS} for f in FOLDS}
_TRACKING = {"windows_per_split": 200, "max_dist": 1.0, "ap_iou": 0.5, "amota_dist": 2.0}


def test_sim_card_is_two_tables_of_at_most_100_columns_with_the_paper_rows() -> None:
    card, quality = card_tables(_STATS, "sim", _TRACKING)
    for table in (card, quality):
        lines = table.text().splitlines()
        assert max(len(line) for line in lines) <= 100, table.title
        assert len(table.rows) == len(FOLDS) * (len(SPLITS) + 1)  # a paper row per fold
    assert [c for c in card.columns[2:]] == [h for _, h in CARD_COLUMNS]
    assert [c for c in quality.columns[2:]] == [h for _, h in TRACKING_COLUMNS]
    paper_iv = card.rows[3]  # eth: train, val, test, paper
    assert paper_iv[:4] == ["", "paper", PAPER_TABLE_IV["eth"]["num_ego"],
                            PAPER_TABLE_IV["eth"]["num_dets"]]
    paper_ii = quality.rows[3]
    assert paper_ii[6:10] == [PAPER_TABLE_II["eth"][k] for k in ("ap_2d", "ap_bev", "amota",
                                                                   "amotp")]
    assert paper_ii[2] == "" and paper_ii[-1] == ""  # the paper has no MOTA, no identity share
    text = quality.text()
    assert "match within 1.0 m" in text and "IoU 0.5" in text and "2.0 m gate" in text
    # the legend comes after the table, not before it
    assert text.index("MOTA, MOTP") > text.index("zara2")


def test_a_card_without_tracking_is_one_table() -> None:
    tables = card_tables(_STATS, "bev")
    assert len(tables) == 1 and "MOTA" not in tables[0].text()
