"""The view's obstacle pieces without a browser: the place form's spec, the drawn shapes'
dimensions, region colours, the contacts list and event-log rows, and the shared scene
(a real viser server) adding, moving, removing obstacles and marking contacts over the limit.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim.obstacles import REGION_NAMES, REGIONS
from web.colors import PALETTE
from web.obstacles_scene import MAX_MARKERS, ObstacleScene, obstacle_mesh, region_color
from web.obstacles_tables import contacts_html, contacts_status, legend_html
from web.panels.events import event_rows, kind_of
from web.panels.obstacles import gizmo_scale, spec_from_fields
from web.protocol import JointMeta

HAND = REGIONS["hand"].label


def test_the_form_gives_the_spec_it_shows():
    box = spec_from_fields("box", (0.1, 0.2, 0.3), 0.5, 0.9, HAND, "fixed", (0.4, -0.4, 1.0))
    assert (box.shape, box.size, box.region, box.mount) == ("box", (0.1, 0.2, 0.3), "hand", "fixed")
    cap = spec_from_fields(
        "capsule", (1, 1, 1), 0.08, 0.3, REGIONS["head"].label, "free", (0, 0, 1)
    )
    assert (cap.size, cap.region, cap.mount) == ((0.08, 0.3), "head", "free")
    assert spec_from_fields("sphere", (1, 1, 1), 0.12, 9.0, HAND, "fixed", (0, 0, 1)).size == (
        0.12,
    )


@pytest.mark.parametrize(
    ("fields", "field"),
    [
        (("sphere", (1, 1, 1), 0.0, 0.3, HAND, "fixed", (0, 0, 1)), "size[0]"),
        (("box", (0.1, 2.0, 0.1), 0.1, 0.3, HAND, "fixed", (0, 0, 1)), "size[1]"),
        (("capsule", (1, 1, 1), 0.2, 0.1, HAND, "fixed", (0, 0, 1)), "size[1]"),
        (("sphere", (1, 1, 1), 0.1, 0.3, "elbow", "fixed", (0, 0, 1)), "region"),
        (("sphere", (1, 1, 1), 0.1, 0.3, HAND, "fixed", (0, 0, 9.0)), "position[2]"),
    ],
)
def test_a_bad_field_is_refused_by_name(fields, field):
    with pytest.raises(ValueError) as err:
        spec_from_fields(*fields)
    assert str(err.value).startswith(f"{field}:")


@pytest.mark.parametrize(
    ("shape", "size", "extents"),
    [
        ("box", (0.1, 0.2, 0.3), (0.1, 0.2, 0.3)),
        ("sphere", (0.12,), (0.12, 0.12, 0.12)),
        ("capsule", (0.08, 0.3), (0.08, 0.08, 0.3)),  # full length along local z
    ],
)
def test_drawn_shapes_have_the_specs_full_dimensions(shape, size, extents):
    mesh = obstacle_mesh(shape, size)
    assert mesh.extents == pytest.approx(extents, rel=0.03)
    assert np.abs(mesh.bounds.mean(axis=0)).max() < 1e-6  # centred on the obstacle's pose
    # The gizmo's arrows reach out of the shape, so they can be grabbed.
    assert gizmo_scale({"shape": shape, "size": list(size)}) > 0.5 * float(max(extents))


def test_every_region_has_its_own_colour_unlike_any_link_state():
    colours = [region_color(r) for r in REGION_NAMES]
    assert len(set(colours)) == len(REGION_NAMES)
    assert not set(colours) & set(PALETTE.values())
    legend = legend_html()
    for r in REGIONS.values():  # every region with its limits, from the one table
        assert r.label in legend and f"{r.quasi_static_limit:.0f} N" in legend


def _contact(cid, force, verdict, **kw):
    base = {
        "contact_id": cid, "obstacle_id": 1, "link": "r_arm_wr_p_link", "region": "hand",
        "mount": "fixed", "kind": "quasi_static", "t_contact": 2.1, "t_end": 2.5,
        "duration": 0.4, "peak_force": force, "limit": 140.0, "verdict": verdict,
        "t_flag": 2.118, "peak_after_flag_share": 0.4,
    }  # fmt: skip
    return {**base, **kw}


OB = {"id": 1, "shape": "sphere", "size": [0.1], "region": "hand", "mount": "fixed",
      "position": [0.0, -0.5, 1.5], "quat": [1, 0, 0, 0]}  # fmt: skip


def test_the_contacts_list_judges_each_contact_newest_first():
    contacts = [_contact(1, 90.0, "within"), _contact(2, 212.0, "exceeded", t_end=None)]
    text = contacts_html(contacts, [OB])
    assert text.index("data-contact='2'") < text.index("data-contact='1'")
    over = text[text.index("data-contact='2'") :].split("</tr>")[0]
    assert "class='exceeded'" in text and "OVER LIMIT" in over and "212 / 140 N" in over
    assert "ongoing" in over and "flag +18 ms" in over and "40 %" in over
    within = text[text.index("data-contact='1'") :].split("</tr>")[0]
    assert "OVER LIMIT" not in within and "within" in within
    assert "1 over the limit" in text
    status = contacts_status(contacts)
    assert "2, **1 over the limit**" in status and "212 N > 140 N" in status
    assert "none" in contacts_status(())


def test_an_event_matched_to_a_contact_is_unplanned_and_names_it():
    joint = {"id": 21, "t_first": 2.12, "conditions": [1, 1, 0]}
    ev = {"event_id": 7, "t_start": 2.12, "t_end": 2.4, "planned": False, "hit_id": None,
          "contact_id": 2, "joints": [joint]}  # fmt: skip
    assert kind_of(ev) == "unplanned"
    joints = [JointMeta(21, "r_arm_wr_p", "r_arm_wr_p_link", "20W")]
    (row,) = event_rows([ev], [], joints, contacts=[_contact(2, 212.0, "exceeded")])
    assert "contact #2: r_arm_wr_p_link → obstacle #1 (hand)" in row
    assert "peak 212 N > limit 140 N" in row and "OVER LIMIT" in row
    assert "+20 ms" in row and "times after contact" in row  # from the contact's first touch
    (bare,) = event_rows([ev], [], joints)  # no contact list: still named, never "no hit"
    assert "contact #2" in bare and "no hit matched" not in bare


def test_the_scene_follows_the_obstacle_list_and_marks_contacts_over_the_limit(viser_server):
    scene = ObstacleScene(viser_server)
    free = {**OB, "id": 2, "shape": "box", "size": [0.1, 0.2, 0.3], "mount": "free"}
    scene.sync([OB, free])
    assert sorted(scene.ids) == [1, 2]
    moved = {**free, "position": [0.3, 0.2, 0.9], "quat": [0.0, 0.0, 0.0, 1.0]}
    scene.sync([OB, moved])
    frame = viser_server.scene._handle_from_node_name["/obstacles/2"]
    assert np.allclose(frame.position, (0.3, 0.2, 0.9)) and np.allclose(frame.wxyz, (0, 0, 0, 1))
    scene.sync([moved])
    assert scene.ids == [2]
    assert "/obstacles/1" not in viser_server.scene._handle_from_node_name

    contacts = [_contact(5, 90.0, "within"), _contact(6, 212.0, "exceeded", t_end=None)]
    scene.sync([OB])
    scene.show_contacts(contacts, [OB], now=10.0, hold=8.0)
    assert scene.marked() == [6]  # only the one over the limit
    scene.show_contacts([contacts[0], {**contacts[1], "t_end": 2.5}], [OB], now=11.0, hold=8.0)
    scene.show_contacts([contacts[0], {**contacts[1], "t_end": 2.5}], [OB], 18.0, 8.0)
    assert scene.marked() == [6]  # kept `hold` s after the contact ended ...
    scene.show_contacts([contacts[0], {**contacts[1], "t_end": 2.5}], [OB], 19.5, 8.0)
    assert scene.marked() == []  # ... then removed, and never drawn again

    # A marker of a contact that leaves the recent list before its end is seen (more than
    # MAX_MARKERS contacts since): it ends then, instead of staying for good.
    scene.show_contacts([_contact(7, 300.0, "exceeded", t_end=None)], [OB], 20.0, 8.0)
    assert scene.marked() == [7]
    later = [_contact(100 + i, 50.0, "within") for i in range(MAX_MARKERS)]
    scene.show_contacts(later, [OB], 21.0, 8.0)
    scene.show_contacts(later, [OB], 28.5, 8.0)
    assert scene.marked() == [7]  # held `hold` s from when it left the list ...
    scene.show_contacts(later, [OB], 29.5, 8.0)
    assert scene.marked() == []  # ... then gone


def test_impact_markers_stay_while_kept_and_go_on_clear(viser_server):
    """An impact marker goes `hold` s after contact; "keep collision marks" passes an
    infinite hold, and "Clear marks" removes what was kept; at most MAX_IMPACTS drawn."""
    from sim import SimConfig, Simulator
    from web.scene import MAX_IMPACTS, RobotScene

    scene = RobotScene(viser_server, Simulator(SimConfig(seed=1)).model, lambda *a: None)

    def hit(hid):
        return {"hit_id": hid, "t_end": 1.0, "point": [0.3, -0.2, 1.0], "peak_force": 90.0}

    scene.show_impacts([hit(1)], now=10.0, hold=1.5)
    assert scene.shown_impacts() == [1]
    scene.show_impacts([hit(1)], now=12.0, hold=1.5)
    assert scene.shown_impacts() == []  # gone after its hold, and never drawn again
    scene.show_impacts([hit(1), hit(2)], now=13.0, hold=float("inf"))
    scene.show_impacts([hit(1), hit(2)], now=1e6, hold=float("inf"))
    assert scene.shown_impacts() == [2]
    scene.clear_impacts()
    assert scene.shown_impacts() == []
    for k in range(3, 3 + MAX_IMPACTS + 5):
        scene.show_impacts([hit(k)], now=20.0, hold=float("inf"))
    assert scene.shown_impacts() == list(range(8, 3 + MAX_IMPACTS + 5))
