"""The Foxglove scene in a recording: the SDK's full schema, fish at body size with ids, pool, circle, slots, links, tf.

A golden run's messages go through a fresh Recorder (what `shoal record` does with them); the
scene is decoded with protobuf from the schema the file itself carries.
"""

import json
import math
from pathlib import Path

import pytest
from foxglove_decode import message_class, message_fields
from mcap.reader import make_reader

from replay.foxglove import BODY_LENGTH_CM, CIRCLE_SEGMENTS, SCENE_TOPIC, TF_EVERY_STATES, TF_TOPIC
from replay.play import NOT_REPLAYED
from replay.recorder import Recorder
from replay.recording import read_recording
from simhub.config import ModelConfig, TaskConfig
from simhub.errors import ShoalError
from simhub.wire.messages import MESSAGE_TYPES

GOLDEN = Path(__file__).parent / "golden" / "lockstep_4fish_default.mcap"


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """The golden 4-fish run's shoal messages recorded again by today's Recorder."""
    path = tmp_path_factory.mktemp("scene") / "run.mcap"
    recorder = Recorder(path, {"policy": "default"}, scene_hz=0)  # every state drawn, to check each one
    for e in read_recording(GOLDEN).entries:
        if e.schema in MESSAGE_TYPES:
            recorder.write(e.topic, e.data, e.log_time_ns)
    recorder.finish()
    return path


def _foxglove_messages(path: Path) -> dict[str, list]:
    """The decoded messages of each Foxglove topic, and each topic's (schema, channel) records under '<topic>!'."""
    out: dict[str, list] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.topic in (SCENE_TOPIC, TF_TOPIC):
                out.setdefault(channel.topic + "!", [(schema, channel)])
                out.setdefault(channel.topic, []).append(
                    message_class(schema.name, schema.data).FromString(message.data)
                )
    return out


def _states() -> list[dict]:
    return read_recording(GOLDEN).of_type("shoal.SwarmState")


def _yaw(q) -> float:
    return 2 * math.atan2(q.z, q.w)


def _bearing(point, centre) -> float:
    return math.atan2(point[1] - centre[1], point[0] - centre[0])


def _angle_gap(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def test_the_scene_channel_carries_the_sdks_full_protobuf_schema(recorded):
    (schema, channel), *_ = _foxglove_messages(recorded)[SCENE_TOPIC + "!"]
    assert schema.name == "foxglove.SceneUpdate" and schema.encoding == "protobuf"
    assert channel.message_encoding == "protobuf"
    fields = message_fields(schema.data)
    # every primitive the old hand-made JSON left as a bare object is defined field by field
    assert fields["foxglove.CubePrimitive"] == ["pose", "size", "color"]
    assert fields["foxglove.TextPrimitive"] == ["pose", "billboard", "font_size", "scale_invariant", "color", "text"]
    for bare in ("SpherePrimitive", "CylinderPrimitive", "TriangleListPrimitive", "ModelPrimitive"):
        assert len(fields[f"foxglove.{bare}"]) >= 3, bare
    assert len(fields) == 19 and sum(len(v) for v in fields.values()) >= 80


def test_every_state_is_drawn_with_the_fish_as_body_sized_boxes_heading_arrows_and_id_labels(recorded):
    scenes, states = _foxglove_messages(recorded)[SCENE_TOPIC], _states()
    assert len(scenes) == len(states) == 101
    width_m = TaskConfig().body_width_cm / 100
    for scene, state in zip(scenes, states, strict=True):
        fish = {e.id: e for e in scene.entities}["fish"]
        assert fish.frame_id == "pool"
        assert fish.timestamp.seconds + fish.timestamp.nanos / 1e9 == pytest.approx(state["stamp"], abs=1e-6)
        assert [t.text for t in fish.texts] == [str(f) for f in state["fish"]] == ["0", "1", "2", "3"]
        for cube, arrow, (x, y), heading in zip(
            fish.cubes, fish.arrows, state["xy_cm"], state["heading_rad"], strict=True
        ):
            assert (cube.size.x, cube.size.y) == pytest.approx((BODY_LENGTH_CM / 100, width_m))  # 44.3 cm x 10 cm
            assert (cube.pose.position.x, cube.pose.position.y) == pytest.approx((x / 100, y / 100))
            assert _angle_gap(_yaw(cube.pose.orientation), heading) < 1e-9
            assert _angle_gap(_yaw(arrow.pose.orientation), heading) < 1e-9
            assert arrow.shaft_length + arrow.head_length > BODY_LENGTH_CM / 200  # reaches past the nose


def test_the_scene_has_the_pool_walls_the_target_circle_each_fish_slot_and_the_neighbour_links(recorded):
    scene, state = _foxglove_messages(recorded)[SCENE_TOPIC][50], _states()[50]
    entities = {e.id: e for e in scene.entities}
    assert set(entities) == {"pool", "formation", "links", "fish"}
    w_m, h_m = ModelConfig().pool_width_cm / 100, ModelConfig().pool_height_cm / 100
    walls = [(p.x, p.y) for p in entities["pool"].lines[0].points]
    assert walls == [(0, 0), (w_m, 0), (w_m, h_m), (0, h_m)] == [(0, 0), (3, 0), (3, 2), (0, 2)]
    circle, *_ = entities["formation"].lines
    centre = [c / 100 for c in state["formation"]["centre_cm"]]
    radius_m = state["formation"]["radius_cm"] / 100
    assert len(circle.points) == CIRCLE_SEGMENTS
    assert all(math.dist((p.x, p.y), centre) == pytest.approx(radius_m) for p in circle.points)
    slots = [(c.pose.position.x, c.pose.position.y) for c in entities["formation"].cylinders]
    assert len(slots) == 4 and all(math.dist(s, centre) == pytest.approx(radius_m) for s in slots)
    fish0 = [v / 100 for v in state["xy_cm"][0]]  # as the plot: the pattern turned to fish 0's angle
    assert _angle_gap(_bearing(slots[0], centre), _bearing(fish0, centre)) < 1e-9
    quarter_chord_m = radius_m * math.sqrt(2)  # 'equal' slots of 4 fish: a square
    assert [math.dist(slots[i], slots[(i + 1) % 4]) for i in range(4)] == pytest.approx([quarter_chord_m] * 4)
    links = entities["links"].lines[0].points
    assert len(links) == 2 * 2 * 4  # two neighbours per fish, a segment (two points) each
    fish_xy = {(round(x / 100, 9), round(y / 100, 9)) for x, y in state["xy_cm"]}
    assert {(round(p.x, 9), round(p.y, 9)) for p in links} <= fish_xy


def test_a_frame_transform_places_the_pool_in_the_world_from_the_first_state_on(recorded):
    messages = _foxglove_messages(recorded)
    (schema, channel), *_ = messages[TF_TOPIC + "!"]
    assert schema.name == "foxglove.FrameTransform" and channel.message_encoding == "protobuf"
    transforms = messages[TF_TOPIC]
    assert len(transforms) == math.ceil(101 / TF_EVERY_STATES)
    first = transforms[0]
    assert (first.parent_frame_id, first.child_frame_id) == ("world", "pool")
    assert (first.translation.x, first.translation.y, first.translation.z) == (-1.5, -1.0, 0.0)  # world: pool centre
    assert first.rotation.w == 1.0
    scene_t0 = messages[SCENE_TOPIC][0].entities[0].timestamp
    assert (first.timestamp.seconds, first.timestamp.nanos) == (scene_t0.seconds, scene_t0.nanos)


def test_the_readers_and_play_pass_over_the_protobuf_channels(recorded):
    rec = read_recording(recorded)
    assert len(rec.of_type("shoal.SwarmState")) == 101
    assert len(rec.of_type("foxglove.SceneUpdate")) == 0  # not JSON: skipped, not an error
    scene = [e for e in rec.entries if e.topic == SCENE_TOPIC]
    assert len(scene) == 101 and all(e.json() is None for e in scene)
    assert {"foxglove.SceneUpdate", "foxglove.FrameTransform"} <= set(NOT_REPLAYED)


def test_a_malformed_state_is_recorded_raw_and_gets_no_drawing(tmp_path):
    recorder = Recorder(tmp_path / "bad.mcap")
    good = json.dumps(_states()[0]).encode()
    bad = json.dumps({**_states()[1], "heading_rad": ["north"] * 4}).encode()
    recorder.write("shoal/swarm/state", bad, 1)
    recorder.write("shoal/swarm/state", good, 2)
    counts = recorder.finish()
    assert counts["received"] == 2 and counts["by_key"]["shoal/swarm/state"] == 2
    assert counts["by_key"][SCENE_TOPIC] == counts["drawn"] - counts["by_key"].get("/tf", 0) == 1  # the good one
    assert len(_foxglove_messages(tmp_path / "bad.mcap")[SCENE_TOPIC]) == 1


@pytest.mark.parametrize("scene_hz", [30.0, 5.0])
def test_states_are_drawn_at_most_scene_hz_a_second_of_log_time_and_all_recorded_raw(tmp_path, scene_hz):
    states = _states()
    path = tmp_path / f"hz{scene_hz}.mcap"
    recorder = Recorder(path, scene_hz=scene_hz)
    step_ns = 4_000_000  # 250 states a second, as a fast lockstep run
    for k, state in enumerate(states):
        recorder.write("shoal/swarm/state", json.dumps(state).encode(), 10**9 + k * step_ns)
    counts = recorder.finish()
    assert counts["by_key"]["shoal/swarm/state"] == len(states)
    period_ns = 1e9 / scene_hz
    with open(path, "rb") as f:
        drawn = [m.log_time for _, c, m in make_reader(f).iter_messages() if c.topic == SCENE_TOPIC]
    every = math.ceil(period_ns / step_ns)  # one state in `every` is drawn
    assert len(drawn) == math.ceil(len(states) / every) < len(states)
    assert drawn[0] == 10**9 and min(b - a for a, b in zip(drawn, drawn[1:], strict=False)) >= period_ns


def test_a_bad_scene_rate_is_a_one_line_error(tmp_path):
    from replay.recorder import check_scene_hz

    with pytest.raises(ShoalError, match="--scene-hz must be a number >= 0 \\(0: draw every state\\), got -1"):
        Recorder(tmp_path / "x.mcap", scene_hz=-1)
    with pytest.raises(ShoalError, match="got nan"):
        check_scene_hz(float("nan"))
