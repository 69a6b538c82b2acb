"""Decoding Foxglove's protobuf messages in a test from the schema a file or a server carries (a FileDescriptorSet)."""

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory


def message_class(schema_name: str, file_descriptor_set: bytes):
    """The protobuf message class of `schema_name` (e.g. foxglove.SceneUpdate), built from the schema's own bytes."""
    files = descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set)
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def message_fields(file_descriptor_set: bytes) -> dict[str, list[str]]:
    """Every message type the schema defines, with its field names, by full name."""
    files = descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set)
    return {f"{f.package}.{m.name}": [x.name for x in m.field] for f in files.file for m in f.message_type}
