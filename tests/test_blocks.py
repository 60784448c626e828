"""iter_blocks: a recording read in time blocks is exactly what load_recording reads."""

from __future__ import annotations

import itertools
import json
import random
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.writer import CompressionType, IndexType, Writer

from amtlog.config import Bed, ChannelMap
from amtlog.errors import BadInput, InputNotFound, MissingChannel
from amtlog.io.ingest import iter_blocks, load_recording
from amtlog.recording import StreamBlock
from amtlog.simulate import SimConfig, StartupSpec, simulate
from amtlog.simulate import write_csv as sim_csv
from amtlog.simulate import write_mcap as sim_mcap

T0 = 1_700_000_000_000_000_000
MS = 1_000_000


def check_exact(path: Path, bed: Bed | None = None, block_s: float = 3.0) -> list[StreamBlock]:
    """The blocks are consecutive, each sample in its block's span, and together they are
    load_recording's streams and warnings."""
    rec = load_recording(path, bed)
    blocks = list(iter_blocks(path, bed, block_s))
    assert blocks and blocks[-1].final and not any(b.final for b in blocks[:-1])
    assert blocks[0].t_from_s == 0.0
    for a, b in itertools.pairwise(blocks):
        assert b.t_from_s == a.t_to_s
    for b in blocks:
        assert list(b.streams) == list(rec.streams)
        for s in b.streams.values():
            assert s.t.size == s.v.size
            if s.t.size:
                assert b.t_from_s <= s.t[0] and s.t[-1] < b.t_to_s
    for name, s in rec.streams.items():
        t = np.concatenate([b.streams[name].t for b in blocks])
        v = np.concatenate([b.streams[name].v for b in blocks])
        assert np.array_equal(t, s.t), name
        assert np.array_equal(v, s.v, equal_nan=True), name
    got = [w for b in blocks for w in b.warnings]
    assert sorted(got) == sorted(rec.warnings)
    return blocks


def write_mcap(path: Path, msgs: list[tuple[str, int, Any]], chunk_size: int = 4096) -> Path:
    """(topic, log_time, message) written in the order given (not sorted)."""
    return write_mcap_with(path, msgs, chunk_size=chunk_size, compression=CompressionType.ZSTD)


def multirate(n: int = 2000, t0: int = T0) -> list[tuple[str, int, Any]]:
    out: list[tuple[str, int, Any]] = []
    for i in range(n):
        lt = t0 + i * 10 * MS
        sp = {"motor_speed": 1480.0 + i, "input_speed": float(i // 4), "output_speed": i / 10}
        out.append(("/tcu/speeds", lt, sp))
        out.append(("/tcu/clutch", lt + 3 * MS, {"clutch_position": 0.02 * i}))
        if i % 500 == 0:
            out.append(("/tcu/gear", lt + 5 * MS, {"gear": i // 500}))
    return out


# --- samples and simulations -----------------------------------------------------------------


@pytest.mark.parametrize("name", ["new_clutch.mcap", "new_clutch.csv", "worn_clutch.mcap"])
@pytest.mark.parametrize("block_s", [2.0, 5.0, 600.0])
def test_samples_exact(samples: Path, name: str, block_s: float) -> None:
    bed = Bed() if name.endswith(".csv") else None
    blocks = check_exact(samples / name, bed, block_s)
    if block_s == 2.0:
        assert len(blocks) > 5


@settings(
    max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    seed=st.integers(0, 1000),
    block_s=st.floats(0.7, 9.0),
    chunk_kib=st.sampled_from([4, 16, 256]),
)
def test_simulated_exact(tmp_path: Path, seed: int, block_s: float, chunk_kib: int) -> None:
    cfg = SimConfig(startups=(StartupSpec(1, 1285.2, 1.0), StartupSpec(2, 900.0, 0.8)), seed=seed)
    sim = simulate(cfg)
    m = tmp_path / f"s{seed}_{chunk_kib}.mcap"
    sim_mcap(sim, m, chunk_size=chunk_kib * 1024)
    c = tmp_path / f"s{seed}.csv"
    sim_csv(sim, c)
    assert len(check_exact(m, None, block_s)) >= 2
    check_exact(c, None, block_s)


# --- MCAP layouts and damage -----------------------------------------------------------------


def test_truncated_mcap(tmp_path: Path) -> None:
    full = write_mcap(tmp_path / "full.mcap", multirate(3000), chunk_size=30_000)
    blob = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(blob[: int(len(blob) * 0.7)])
    blocks = check_exact(cut, None, 2.0)
    assert any("truncated" in w for w in blocks[0].warnings)


def test_chunks_overlapping_in_time(tmp_path: Path) -> None:
    # each topic written whole, one after the other: every chunk of the clutch topic overlaps
    # in time chunks of the speeds topic written long before
    msgs = sorted(multirate(3000), key=lambda m: m[0])
    p = write_mcap(tmp_path / "o.mcap", msgs, chunk_size=8000)
    blocks = check_exact(p, None, 2.0)
    assert len(blocks) > 10


def test_out_of_order_messages_across_chunks(tmp_path: Path) -> None:
    msgs = multirate(1500)
    random.Random(3).shuffle(msgs)
    # a few exact ties in log_time on one topic: their order must stay the file's
    msgs += [("/tcu/speeds", T0 + 100 * 10 * MS, {"motor_speed": -1.0})] * 3
    p = write_mcap(tmp_path / "r.mcap", msgs, chunk_size=3000)
    rec = load_recording(p)
    assert any("out of log_time order" in w for w in rec.warnings)
    check_exact(p, None, 1.5)


def test_field_on_two_topics_and_optional_channel(tmp_path: Path) -> None:
    msgs = multirate(1200)
    msgs.append(("/other", T0 + 7, {"gear": 3}))
    msgs.append(("/bed", T0 + 9_000 * MS, {"clutch_torque": 12.0}))  # only near the end
    p = write_mcap(tmp_path / "g.mcap", msgs)
    blocks = check_exact(p, None, 2.0)
    assert "clutch_torque" in blocks[0].streams and blocks[0].streams["clutch_torque"].t.size == 0
    assert any("several topics" in w for w in blocks[0].warnings)


def test_field_named_but_never_a_number_is_no_channel(tmp_path: Path) -> None:
    msgs = multirate(800)
    msgs += [("/bed", T0 + i * MS, {"clutch_torque": None}) for i in range(50)]
    p = write_mcap(tmp_path / "n.mcap", msgs)
    blocks = check_exact(p, None, 2.0)
    assert "clutch_torque" not in blocks[0].streams


def test_bad_json_and_unchunked(tmp_path: Path) -> None:
    msgs = multirate(600)
    msgs.insert(300, ("/tcu/speeds", T0 + 2_995 * MS, b"{not json"))
    p = write_mcap(tmp_path / "j.mcap", msgs)
    check_exact(p, None, 1.0)
    u = tmp_path / "u.mcap"
    with u.open("wb") as f:
        w = Writer(f, use_chunking=False)
        w.start()
        sid = w.register_schema("m", "jsonschema", b"{}")
        ids: dict[str, int] = {}
        for topic, lt, m in multirate(600):
            if topic not in ids:
                ids[topic] = w.register_channel(topic, "json", sid)
            w.add_message(ids[topic], lt, json.dumps(m).encode(), lt)
        w.finish()
    check_exact(u, None, 1.0)


def test_bed_mapping_and_units(tmp_path: Path) -> None:
    msgs = [
        (t, lt, {"x": m["clutch_position"] / 1000.0}) if t == "/tcu/clutch" else (t, lt, m)
        for t, lt, m in multirate(900)
    ]
    bed = Bed(channels={"clutch_position": ChannelMap("clutch_position", field="x", unit="m")})
    check_exact(write_mcap(tmp_path / "b.mcap", msgs), bed, 2.0)


# --- CSV -------------------------------------------------------------------------------------

HEADER = "time,motor_speed,input_speed,output_speed,clutch_position,gear"


def csv_rows(n: int) -> list[str]:
    return [f"{i * 0.01:.2f},{1000 + i},{i},{i / 2},{i * 0.1:.1f},{i // 300}" for i in range(n)]


def test_csv_bad_rows_and_backwards_time(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import amtlog.io.csv as csv_reader

    monkeypatch.setattr(csv_reader, "_CSV_BATCH_BYTES", 997)  # line numbers across many batches
    rows = csv_rows(2000)
    rows[450] = "4.50,abc,4,2,0.4,0"
    rows[1203] = "12.03,NaN,9,4.5,0.9,1"
    rows.insert(1500, "3.00,1,1,1,1,1")  # back to 3 s after 14.99 s
    rows.insert(1700, "16.00,1,1,1,1,1")  # repeats the time of a later row? no: a jump ahead
    p = tmp_path / "b.csv"
    p.write_text(HEADER + "\n" + "\n".join(rows) + "\n")
    rec = load_recording(p)
    assert any("line 452" in w and "(column 'motor_speed': 2)" in w for w in rec.warnings)
    assert any("time runs backwards at line 1502" in w for w in rec.warnings)
    blocks = check_exact(p, None, 2.0)
    assert len(blocks) > 5


def test_csv_quoted_field_late_in_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import amtlog.io.csv as csv_reader

    monkeypatch.setattr(csv_reader, "_CSV_BATCH_BYTES", 2000)
    rows = csv_rows(1500)
    rows[1200] = '12.00,"1200",1200,600,120.0,4'  # a quote only after many batches
    p = tmp_path / "q.csv"
    p.write_text(HEADER + "\n" + "\n".join(rows) + "\n")
    check_exact(p, None, 2.0)


def test_csv_optional_column_without_numbers(tmp_path: Path) -> None:
    p = tmp_path / "o.csv"
    p.write_text(HEADER + ",output_torque\n" + "".join(r + ",\n" for r in csv_rows(500)))
    blocks = check_exact(p, None, 1.0)
    assert "output_torque" not in blocks[0].streams
    assert any("output_torque" in w for w in blocks[0].warnings)


# --- errors ----------------------------------------------------------------------------------


def test_errors_before_any_block(tmp_path: Path) -> None:
    with pytest.raises(InputNotFound):
        iter_blocks(tmp_path / "nothere.mcap")
    fake = tmp_path / "fake.mcap"
    fake.write_bytes(b"hello\n" * 10)
    with pytest.raises(BadInput, match="not an MCAP file"):
        iter_blocks(fake)
    no_gear = write_mcap(tmp_path / "ng.mcap", [m for m in multirate(300) if m[0] != "/tcu/gear"])
    with pytest.raises(MissingChannel, match="required channel gear not found"):
        iter_blocks(no_gear)
    bed = Bed(channels={"gear": ChannelMap("gear", topic="/nope")})
    with pytest.raises(MissingChannel, match="topic /nope is not in the file"):
        iter_blocks(write_mcap(tmp_path / "a.mcap", multirate(300)), bed)
    m = tmp_path / "m.csv"
    m.write_text("time,motor_speed,input_speed,output_speed,gear\n0,1,2,3,1\n")
    with pytest.raises(MissingChannel, match="required channel clutch_position"):
        iter_blocks(m)
    with pytest.raises(ValueError, match="block_s must be a positive number"):
        iter_blocks(m, None, 0.0)


@pytest.mark.parametrize(
    ("text", "error", "match"),
    [
        ("", BadInput, "empty CSV"),
        (HEADER + "\n", BadInput, "no data rows"),
        (HEADER + "\nx,y,z,w,v,u\na,b,c,d,e,f\n", BadInput, "no usable data rows"),
        (HEADER + "\n0,1,2,3,,1\n1,1,2,3,,1\n", MissingChannel, "clutch_position"),
    ],
)
def test_csv_errors_as_load_recording(
    tmp_path: Path, text: str, error: type[Exception], match: str
) -> None:
    p = tmp_path / "e.csv"
    p.write_text(text)
    with pytest.raises(error, match=match):
        load_recording(p)
    with pytest.raises(error, match=match):
        list(iter_blocks(p))


# --- the plan from the summary (index_scan) ----------------------------------------------------


def write_mcap_with(path: Path, msgs: list[tuple[str, int, Any]], **kw: Any) -> Path:
    """The same, with the Writer's options ``kw`` (summary, indexes, compression ...)."""
    with path.open("wb") as f:
        w = Writer(f, **kw)
        w.start()
        sid = w.register_schema("m", "jsonschema", b"{}")
        ids: dict[str, int] = {}
        for topic, lt, m in msgs:
            if topic not in ids:
                ids[topic] = w.register_channel(topic, "json", sid)
            data = m if isinstance(m, bytes) else json.dumps(m).encode()
            w.add_message(ids[topic], lt, data, lt)
        w.finish()
    return path


def layouts(tmp_path: Path) -> dict[str, Path]:
    late = multirate(1200)
    late.append(("/other", T0 + 7, {"gear": 3}))
    late.append(("/bed", T0 + 9_000 * MS, {"clutch_torque": 12.0}))
    named = multirate(800) + [("/bed", T0 + i * MS, {"clutch_torque": None}) for i in range(50)]
    shuffled = multirate(1500)
    random.Random(5).shuffle(shuffled)
    # gear on the big channel, late: that channel is counted, not joined, in the plan
    counted = multirate(1500)
    speeds = {"motor_speed": 1.0, "input_speed": 1.0, "output_speed": 1.0, "gear": 9}
    counted.append(("/tcu/speeds", T0 + 9_000 * MS, speeds))
    return {
        "plain": write_mcap(tmp_path / "p.mcap", multirate(2000)),
        "by_topic": write_mcap(
            tmp_path / "t.mcap", sorted(multirate(3000), key=lambda m: m[0]), chunk_size=8000
        ),
        "shuffled": write_mcap(tmp_path / "s.mcap", shuffled, chunk_size=3000),
        "late_and_two_topics": write_mcap(tmp_path / "l.mcap", late),
        "named_never_number": write_mcap(tmp_path / "n.mcap", named),
        "counted_two_topics": write_mcap(tmp_path / "c.mcap", counted, chunk_size=3000),
    }


def test_index_scan_agrees_with_scan(tmp_path: Path) -> None:
    from amtlog.io.mcap.plan import index_scan, scan
    from amtlog.io.mcap.recording import field_requests

    requests = list(field_requests(Bed()).values())
    for name, p in layouts(tmp_path).items():
        fast, full = index_scan(p, requests), scan(p, requests)
        assert fast is not None, name
        assert fast.present == full.present, name
        assert fast.channels == full.channels, name
        assert fast.message_counts == full.message_counts, name
        assert sorted(fast.warnings) == sorted(full.warnings), name
        assert [(c.pos, c.end, sorted(c.index_spans)) for c in fast.pieces] == [
            (c.pos, c.end, sorted(c.index_spans)) for c in full.pieces
        ], name
        for a, b in zip(fast.pieces, full.pieces, strict=True):
            assert a.first_ns.keys() == b.first_ns.keys(), name
            assert all(a.first_ns[c] <= b.first_ns[c] for c in a.first_ns), name  # a bound


def test_blocks_from_the_summary_need_no_first_pass(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import amtlog.io.mcap.recording as recording  # the block reader plans with these

    def refuse(*_a: Any) -> Any:
        raise AssertionError("a pass over the whole file")

    monkeypatch.setattr(recording, "scan", refuse)
    monkeypatch.setattr(recording, "count_samples", refuse)  # no field is on two topics
    for name, p in layouts(tmp_path).items():
        if "two_topics" not in name:
            check_exact(p, None, 2.0)


def test_field_on_a_counted_channel(tmp_path: Path) -> None:
    blocks = check_exact(layouts(tmp_path)["counted_two_topics"], None, 2.0)
    assert any("'gear' is on several topics" in w for w in blocks[0].warnings)


def test_field_proved_in_a_chunk_the_parser_would_skip(tmp_path: Path) -> None:
    # the key spelled with an escape, in the last chunk only: its name never occurs as such
    msgs = multirate(1500)
    msgs.append(("/bed", T0 + 14_000 * MS, b'{"clutch_t\\u006frque": 5.0}'))
    p = write_mcap(tmp_path / "e.mcap", msgs, chunk_size=3000)
    blocks = check_exact(p, None, 2.0)
    assert sum(b.streams["clutch_torque"].t.size for b in blocks) == 1


def test_damage_the_plan_did_not_open_is_found_by_the_read(tmp_path: Path) -> None:
    from amtlog.io.mcap.plan import index_scan
    from amtlog.io.mcap.recording import field_requests

    msgs = multirate(3000)
    p = write_mcap_with(
        tmp_path / "d.mcap", msgs, chunk_size=20_000, compression=CompressionType.NONE
    )
    blob = bytearray(p.read_bytes())
    at = blob.index(b'"clutch_position": 40.0')  # a payload in a middle chunk
    blob[at + 20] = ord("7")  # still a number: only the CRC tells
    p.write_bytes(bytes(blob))
    assert index_scan(p, list(field_requests(Bed()).values())) is not None
    blocks = check_exact(p, None, 2.0)
    assert any("CRC" in w for w in blocks[-1].warnings)


@pytest.mark.parametrize(
    "kw",
    [
        {"use_summary_offsets": False, "use_statistics": False},  # no statistics: no counts
        {"index_types": IndexType.NONE},  # no message indexes
    ],
)
def test_summary_without_what_the_plan_needs(tmp_path: Path, kw: dict[str, Any]) -> None:
    from amtlog.io.mcap.plan import index_scan
    from amtlog.io.mcap.recording import field_requests

    p = write_mcap_with(tmp_path / "x.mcap", multirate(1500), chunk_size=8000, **kw)
    assert index_scan(p, list(field_requests(Bed()).values())) is None
    check_exact(p, None, 2.0)


@pytest.mark.parametrize("in_turn", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_order_of_many_pieces_at_once_as_one_by_one(seed: int, in_turn: bool) -> None:
    """_Order.add_many (all pieces read since the last block, grouped at once) counts the
    out-of-order samples as adding each piece alone does, pieces arriving in any order, some
    empty, some out of order inside; or (``in_turn``) in the file's order, some never read,
    as the block reader reads a file whose chunks are in log_time order (counted at once)."""
    from amtlog.io.mcap.recording import _Order

    rng = np.random.default_rng(seed)
    never = {10, 11, 30, 61} if in_turn else {61}
    pieces = []
    for number in range(60):
        n = int(rng.integers(0, 12))
        lt = np.sort(rng.integers(0, 10_000, n)).astype(np.int64)
        if number % 7 == 3 and n > 2 and not (in_turn and number < 40):
            lt[[0, -1]] = lt[[-1, 0]]  # out of order inside the piece
        pieces.append(lt)
    in_file = [n for n in range(60) if n not in never]
    arrival = in_file if in_turn else rng.permutation(60).tolist()
    one, many = _Order(never), _Order(never)
    for k in range(0, len(arrival), 9):  # a block's worth of pieces at a time
        batch = arrival[k : k + 9]
        for number in batch:
            one.add(number, pieces[number])
        mixed = rng.permutation(batch).tolist()  # their samples in any order of pieces
        lt = np.concatenate([pieces[i] for i in mixed] + [np.empty(0, np.int64)])
        pcs = np.concatenate([np.full(pieces[i].size, i) for i in mixed] + [np.empty(0, int)])
        many.add_many(batch, lt, pcs.astype(np.int64))
        assert (many.back, many.next, many.max, many.pending.keys()) == (
            one.back,
            one.next,
            one.max,
            one.pending.keys(),
        )
    assert one.next == 60 and one.back > 0


@pytest.mark.parametrize("length", [19, 242605, 2**63 - 1])
def test_a_damaged_header_record_is_refused_in_blocks_as_whole(length: int, tmp_path: Path) -> None:
    """The header record's length damaged: the record walk cannot reach the first chunk, and
    the block reader, which could through the summary's index, refuses the file alike (it read
    it without a word before: a fuzz case, seed 1, case 1569)."""
    import struct

    data = bytearray(
        (Path(__file__).resolve().parent.parent / "samples/new_clutch.mcap").read_bytes()
    )
    assert data[8] == 0x01  # the header record follows the magic
    struct.pack_into("<Q", data, 9, length)
    p = tmp_path / "h.mcap"
    p.write_bytes(bytes(data))
    with pytest.raises(BadInput) as whole:
        load_recording(p)
    with pytest.raises(BadInput) as blocks:
        list(iter_blocks(p))
    assert str(blocks.value) == str(whole.value)
    assert "damaged before its first complete chunk" in str(whole.value)
