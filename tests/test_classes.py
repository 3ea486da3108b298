"""Table 1 as read from datasets/classes.csv."""

import pytest

from riskmap.classes import ClassTableError, load_class_table


def test_groupings_in_id_order():
    t = load_class_table()
    assert t.names == ("individual", "type", "safety")
    assert len(t.individual_classes) == 16
    assert t.individual_classes[:3] == ("door frame", "door", "door handle")
    assert t.individual_classes[-1] == "shelf"
    assert t.grouping("type").classes == (
        "door", "trolleys", "tools", "shelves", "transports", "scooter", "lift truck", "human",
        "office chair")
    assert t.grouping("safety").classes == ("static", "dynamic", "human")


def test_maps_and_members():
    t = load_class_table()
    ind_type = t.mapping("individual", "type")
    assert ind_type["rack"] == ind_type["shelf"] == "shelves"
    assert ind_type["door frame"] is None and ind_type["laptop"] == "tools"
    ind_safety = t.to_safety("individual")
    assert {c for c, s in ind_safety.items() if s is None} == {
        "door frame", "door handle", "laptop", "drill", "hammer"}
    assert t.to_safety("type") == {
        "door": "dynamic", "trolleys": "static", "tools": None, "shelves": "static",
        "transports": "dynamic", "scooter": "dynamic", "lift truck": "dynamic",
        "human": "human", "office chair": "dynamic"}
    assert t.safety_members("individual") == {
        "static": ["trolley", "rack", "trolley long", "shelf"],
        "dynamic": ["door", "europallet", "scooter", "lift truck", "office chair", "carton"],
        "human": ["human"]}
    assert t.safety_members("type")["static"] == ["trolleys", "shelves"]
    g = t.grouping("type")
    assert g.contiguous_id("shelf") == 3 and g.contiguous_id("hammer") == 2
    assert t.grouping("safety").contiguous_id("hammer") is None


def test_paper_lookup_rows_from_table2():
    """The paper's "safety class by lookup" rows are the member means (individual, plain)."""
    t = load_class_table()
    plain = {"carton": 81.76, "door": 73.63, "europallet": 79.52, "human": 82.84,
             "lift truck": 87.78, "office chair": 80.65, "rack": 49.89, "scooter": 40.16,
             "shelf": 61.76, "trolley": 70.95, "trolley long": 81.63}
    got = {s: round(sum(plain[c] for c in m) / len(m), 2)
           for s, m in t.safety_members("individual").items()}
    assert got == {"static": 66.06, "dynamic": 73.92, "human": 82.84}


def test_errors_name_the_valid_choices(tmp_path):
    t = load_class_table()
    with pytest.raises(ClassTableError, match="valid groupings: individual, type, safety"):
        t.grouping("saftey")
    with pytest.raises(ClassTableError, match="unknown category 'forklift'.*lift truck"):
        t.check_individual("forklift")


def test_a_new_grouping_is_one_edit(tmp_path):
    src = load_class_table().path.read_text().splitlines()
    new = {"background": ",0,background", "static": ",1,still", "dynamic": ",2,moving",
           "human": ",3,person"}
    rows = [src[0] + ",motion_id,motion"]
    rows += [line + new[line.rsplit(",", 1)[1]] for line in src[1:]]
    p = tmp_path / "classes.csv"
    p.write_text("\n".join(rows) + "\n")
    t = load_class_table(p)
    assert t.names == ("individual", "type", "safety", "motion")
    assert t.grouping("motion").classes == ("still", "moving", "person")
    assert t.to_safety("motion") == {"still": "static", "moving": "dynamic", "person": "human"}
    assert t.grouping("motion").contiguous_id("carton") == 1


def test_malformed_tables_fail_clearly(tmp_path):
    src = load_class_table().path.read_text().splitlines()
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(src[:5] + [src[5].replace(",1,static", ",2,static")]) + "\n")
    with pytest.raises(ClassTableError, match="safety_id 2 names both"):
        load_class_table(bad)
    mixed = tmp_path / "mixed.csv"
    rows = [src[0] + ",mix_id,mix"]
    rows += [line + (",0,background" if line.endswith("background") else ",1,thing")
             for line in src[1:]]
    mixed.write_text("\n".join(rows) + "\n")
    with pytest.raises(ClassTableError, match="maps to both"):
        load_class_table(mixed).to_safety("mix")
    with pytest.raises(ClassTableError, match="not found"):
        load_class_table(tmp_path / "nope.csv")
