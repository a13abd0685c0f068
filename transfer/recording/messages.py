"""The platform's own protobuf message, built from descriptors at import time.

``transfer.Step`` (topic ``/step``): one environment step, with its true reward and terms and
the learned reward when there is one: the complete record, from which demonstrations are read
back. Protobuf (not JSON) so that Rerun and Foxglove can decode it; what they draw comes from
the standard messages beside it (``transfer.recording.mcap_files``).
"""

from __future__ import annotations

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

_F = descriptor_pb2.FieldDescriptorProto


def _message(
    file: descriptor_pb2.FileDescriptorProto,
    name: str,
    fields: list[tuple[str, int, int, str | None]],
) -> None:
    message = file.message_type.add(name=name)
    for number, (field, kind, label, type_name) in enumerate(fields, start=1):
        entry = message.field.add(name=field, number=number, type=kind, label=label)
        if type_name:
            entry.type_name = type_name


def _build() -> dict[str, type]:
    file = descriptor_pb2.FileDescriptorProto(
        name="transfer/recording.proto", package="transfer", syntax="proto3"
    )
    one, many = _F.LABEL_OPTIONAL, _F.LABEL_REPEATED
    _message(
        file,
        "RewardTerm",
        [("name", _F.TYPE_STRING, one, None), ("value", _F.TYPE_DOUBLE, one, None)],
    )
    _message(
        file,
        "Step",
        [
            ("episode", _F.TYPE_UINT32, one, None),
            ("step", _F.TYPE_UINT32, one, None),
            ("observation", _F.TYPE_DOUBLE, many, None),
            ("action", _F.TYPE_DOUBLE, many, None),
            ("true_reward", _F.TYPE_DOUBLE, one, None),
            ("reward_terms", _F.TYPE_MESSAGE, many, ".transfer.RewardTerm"),
            ("learned_reward", _F.TYPE_DOUBLE, one, None),
            ("has_learned_reward", _F.TYPE_BOOL, one, None),
            ("terminated", _F.TYPE_BOOL, one, None),
            ("truncated", _F.TYPE_BOOL, one, None),
            ("sim_time", _F.TYPE_DOUBLE, one, None),
            ("next_observation", _F.TYPE_DOUBLE, many, None),
        ],
    )
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file)
    return {
        name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"transfer.{name}"))
        for name in ("RewardTerm", "Step")
    }


_CLASSES = _build()
RewardTerm = _CLASSES["RewardTerm"]
Step = _CLASSES["Step"]
