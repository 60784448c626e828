"""Rebuild tests/data/conformance/ from the MCAP repository's conformance inputs.

The official conformance files (github.com/foxglove/mcap, tests/conformance/data/, MIT
licence) are stored in that repository with Git LFS, so a snapshot without LFS holds only
their pointers (sha256 and size) and, beside each, the JSON list of the records the file
holds.  This script writes each chosen file from that JSON with the official Python writer
and the options its name encodes, exactly as the repository's own writer conformance test
does (python/mcap/tests/run_writer_test.py), and keeps it only if its sha256 is the LFS
pointer's: the files here are the official bytes.

    python tests/data/conformance/make_conformance.py GIT_DIR_OF_FOXGLOVE_MCAP

The ``pad`` variants (records with extra bytes at their end) are written by the
TypeScript writer only; they are not here.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from io import BytesIO
from pathlib import Path
from typing import Any

from mcap.records import Attachment, Channel, Header, McapRecord, Message, Metadata, Schema
from mcap.writer import CompressionType, IndexType, Writer

HERE = Path(__file__).resolve().parent
DATA = "tests/conformance/data"
CHOSEN = [
    "NoData/NoData",
    "NoData/NoData-st-sum",
    "OneAttachment/OneAttachment",
    "OneAttachment/OneAttachment-ax-st-sum",
    "OneMetadata/OneMetadata",
    "OneMetadata/OneMetadata-mdx-st-sum",
    "OneMessage/OneMessage",
    "OneMessage/OneMessage-ch",
    "OneMessage/OneMessage-ch-chx-mx",
    "OneMessage/OneMessage-ch-chx-mx-st-sum",
    "OneMessage/OneMessage-ch-chx-mx-rch-rsh-st-sum",
    "OneMessage/OneMessage-ch-chx-mx-rch-sum",
    "OneMessage/OneMessage-st-sum",
    "OneMessage/OneMessage-rch-rsh-st-sum",
    "OneSchemalessMessage/OneSchemalessMessage",
    "OneSchemalessMessage/OneSchemalessMessage-ch-chx-mx-st-sum",
    "OneSchemalessMessage/OneSchemalessMessage-ch-chx-mx-rch-st-sum",
    "TenMessages/TenMessages",
    "TenMessages/TenMessages-ch",
    "TenMessages/TenMessages-ch-mx",
    "TenMessages/TenMessages-ch-chx",
    "TenMessages/TenMessages-ch-chx-mx",
    "TenMessages/TenMessages-ch-chx-mx-st",
    "TenMessages/TenMessages-ch-chx-mx-st-sum",
    "TenMessages/TenMessages-ch-chx-mx-rch-rsh-st-sum",
    "TenMessages/TenMessages-ch-rch-rsh-st-sum",
    "TenMessages/TenMessages-rch-rsh-st-sum",
    "TenMessages/TenMessages-st-sum",
    "TenMessages/TenMessages-st",
]


def _value(klass: type[McapRecord], name: str, value: Any) -> Any:
    kind = klass.__dataclass_fields__[name].type
    if kind in (int, "int"):
        return int(value)
    if kind in (bytes, "bytes"):
        return bytes(int(v) for v in value)
    if str(kind).startswith(("Dict[int, int]", "dict[int, int]")):
        return {int(k): int(v) for k, v in value.items()}
    return value


def _record(kind: str, fields: list[list[Any]]) -> McapRecord:
    klass = next(c for c in McapRecord.__subclasses__() if c.__name__ == kind)
    return klass(**{k: _value(klass, k, v) for k, v in fields})


def write(features: list[str], records: list[dict[str, Any]]) -> bytes:
    """The file the official writer makes of ``records`` with the options ``features``."""
    index = IndexType.NONE
    for flag, kind in (("ax", IndexType.ATTACHMENT), ("chx", IndexType.CHUNK)):
        if flag in features:
            index |= kind
    for flag, kind in (("mx", IndexType.MESSAGE), ("mdx", IndexType.METADATA)):
        if flag in features:
            index |= kind
    out = BytesIO()
    w = Writer(
        output=out,
        index_types=index,
        compression=CompressionType.NONE,
        repeat_channels="rch" in features,
        repeat_schemas="rsh" in features,
        use_chunking="ch" in features,
        use_statistics="st" in features,
        use_summary_offsets="sum" in features,
        enable_crcs=True,
        enable_data_crcs=True,
    )
    channels: set[str] = set()
    schemas: set[str] = set()
    for line in records:
        r = _record(line["type"], line["fields"])
        if isinstance(r, Header):
            w.start(r.profile, r.library)
        elif isinstance(r, Attachment):
            w.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
        elif isinstance(r, Channel) and r.topic not in channels:
            w.register_channel(r.topic, r.message_encoding, r.schema_id, r.metadata)
            channels.add(r.topic)
        elif isinstance(r, Message):
            w.add_message(r.channel_id, r.log_time, r.data, r.publish_time, r.sequence)
        elif isinstance(r, Schema) and r.name not in schemas:
            w.register_schema(r.name, r.encoding, r.data)
            schemas.add(r.name)
        elif isinstance(r, Metadata):
            w.add_metadata(r.name, r.metadata)
    w.finish()
    return out.getvalue()


def main(git_dir: str) -> None:
    def show(path: str) -> bytes:
        cmd = ["git", f"--git-dir={git_dir}", "show", f"HEAD:{path}"]
        return subprocess.run(cmd, capture_output=True, check=True).stdout

    commit = subprocess.run(
        ["git", f"--git-dir={git_dir}", "rev-parse", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    manifest: dict[str, Any] = {"source": f"github.com/foxglove/mcap@{commit}", "files": {}}
    for name in CHOSEN:
        pointer = show(f"{DATA}/{name}.mcap").decode()
        oid = pointer.split("sha256:")[1].split()[0]
        doc = json.loads(show(f"{DATA}/{name}.json"))
        features = doc["meta"]["variant"]["features"]
        data = write(features, doc["records"])
        if hashlib.sha256(data).hexdigest() != oid:
            raise SystemExit(f"{name}: the writer's bytes are not the official file's")
        topics: dict[str, int] = {}
        ids: dict[int, str] = {}
        for r in doc["records"]:
            f = dict(r["fields"])
            if r["type"] == "Channel":
                ids[int(f["id"])] = f["topic"]
                topics.setdefault(f["topic"], 0)
            elif r["type"] == "Message":
                topics[ids[int(f["channel_id"])]] += 1
        file = Path(name).name + ".mcap"
        (HERE / file).write_bytes(data)
        manifest["files"][file] = {"sha256": oid, "features": features, "topics": topics}
    rows = [f"  {json.dumps(k)}: {json.dumps(v)}" for k, v in sorted(manifest["files"].items())]
    text = '{\n "source": ' + json.dumps(manifest["source"]) + ',\n "files": {\n'
    (HERE / "manifest.json").write_text(text + ",\n".join(rows) + "\n }\n}\n")


if __name__ == "__main__":
    main(sys.argv[1])
