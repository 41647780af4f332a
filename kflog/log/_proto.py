"""Protobuf descriptions derived at run time from kflog's pydantic models.

A model ``kflog.<Name>`` becomes the proto3 message ``kflog.<Name>`` in the file
``kflog/<Name>.proto``; nested models become further messages of that file. Field
numbers follow the order of the model's fields (1, 2, ...), which is why a schema
only evolves by appending fields (README "Schema versions").

Mapping: ``str`` and ``Literal[str, ...]`` -> ``string``, ``int`` -> ``sint64``,
``float`` -> ``double``, ``bool`` -> ``bool``, a nested model -> a message,
``list[X]`` -> ``repeated X``, ``X | None`` -> proto3 ``optional X`` (presence, so
``None`` round-trips).
"""

from __future__ import annotations

import types
import typing
from dataclasses import dataclass
from functools import cache
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import Message
from pydantic import BaseModel

from schemas import KflogMessage

_FDP = descriptor_pb2.FieldDescriptorProto
_SCALARS: dict[type, int] = {
    str: _FDP.TYPE_STRING,
    bool: _FDP.TYPE_BOOL,
    int: _FDP.TYPE_SINT64,
    float: _FDP.TYPE_DOUBLE,
}
PACKAGE = "kflog"


@dataclass(frozen=True)
class FieldPlan:
    """How one model field maps to one protobuf field."""

    name: str
    number: int
    repeated: bool
    optional: bool
    model: type[BaseModel] | None  # nested model, or None for a scalar
    scalar: int  # FieldDescriptorProto type


def _strip(annotation: Any) -> Any:
    while typing.get_origin(annotation) is typing.Annotated:
        annotation = typing.get_args(annotation)[0]
    return annotation


def _analyse(owner: type[BaseModel], name: str, annotation: Any) -> tuple[bool, bool, Any]:
    """Return (repeated, optional, element type) of a field annotation."""
    annotation = _strip(annotation)
    optional = False
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(args) != 1 or len(typing.get_args(annotation)) != 2:
            raise TypeError(f"{owner.__name__}.{name}: only `X | None` unions are supported")
        optional, annotation = True, _strip(args[0])
        origin = typing.get_origin(annotation)
    repeated = origin is list
    if repeated:
        if optional:
            raise TypeError(f"{owner.__name__}.{name}: `list[...] | None` is not supported")
        annotation = _strip(typing.get_args(annotation)[0])
        if typing.get_origin(annotation) is not None and typing.get_origin(
            annotation
        ) is not typing.Literal:
            raise TypeError(f"{owner.__name__}.{name}: nested containers are not supported")
    if typing.get_origin(annotation) is typing.Literal:
        values = typing.get_args(annotation)
        if not all(isinstance(v, str) for v in values):
            raise TypeError(f"{owner.__name__}.{name}: only Literal[str, ...] is supported")
        annotation = str
    return repeated, optional, annotation


@cache
def field_plan(model: type[BaseModel]) -> tuple[FieldPlan, ...]:
    """Return the protobuf layout of ``model``'s fields, in field-number order."""
    plans = []
    for number, (name, info) in enumerate(model.model_fields.items(), start=1):
        repeated, optional, elem = _analyse(model, name, info.annotation)
        if isinstance(elem, type) and issubclass(elem, BaseModel):
            plans.append(FieldPlan(name, number, repeated, optional, elem, _FDP.TYPE_MESSAGE))
        elif elem in _SCALARS:
            plans.append(FieldPlan(name, number, repeated, optional, None, _SCALARS[elem]))
        else:
            raise TypeError(
                f"{model.__name__}.{name}: type {elem!r} has no protobuf mapping "
                "(use str, int, float, bool, Literal[str], a model, list or `| None`)"
            )
    return tuple(plans)


def _message_proto(model: type[BaseModel]) -> descriptor_pb2.DescriptorProto:
    msg = descriptor_pb2.DescriptorProto(name=model.__name__)
    for p in field_plan(model):
        f = msg.field.add(name=p.name, number=p.number, type=p.scalar)
        f.label = _FDP.LABEL_REPEATED if p.repeated else _FDP.LABEL_OPTIONAL
        if p.model is not None:
            f.type_name = f".{PACKAGE}.{p.model.__name__}"
        elif p.optional:
            # proto3 `optional`: a synthetic one-field oneof named `_<field>`.
            f.proto3_optional = True
            f.oneof_index = len(msg.oneof_decl)
            msg.oneof_decl.add(name=f"_{p.name}")
    return msg


def _nested_models(model: type[BaseModel]) -> list[type[BaseModel]]:
    """``model`` and every model reachable from it, each once, ``model`` first."""
    seen: list[type[BaseModel]] = []

    def visit(m: type[BaseModel]) -> None:
        if m in seen:
            return
        seen.append(m)
        for p in field_plan(m):
            if p.model is not None:
                visit(p.model)

    visit(model)
    names = [m.__name__ for m in seen]
    if len(set(names)) != len(names):
        raise TypeError(f"{model.__name__}: two nested models share a name ({names})")
    return seen


def message_name(model: type[KflogMessage]) -> str:
    """The protobuf message name (without package) of a kflog-encoded model."""
    prefix = f"{PACKAGE}."
    if not model.schema_name.startswith(prefix) or model.schema_name[len(prefix) :] != (
        model.__name__
    ):
        raise TypeError(
            f"{model.__name__}: schema_name must be '{prefix}{model.__name__}' "
            f"(got {model.schema_name!r})"
        )
    return model.__name__


@cache
def file_descriptor_set(model: type[KflogMessage]) -> descriptor_pb2.FileDescriptorSet:
    """The FileDescriptorSet describing ``model`` (one self-contained proto3 file)."""
    message_name(model)
    fdp = descriptor_pb2.FileDescriptorProto(
        name=f"{PACKAGE}/{model.__name__}.proto", package=PACKAGE, syntax="proto3"
    )
    for m in _nested_models(model):
        fdp.message_type.append(_message_proto(m))
    return descriptor_pb2.FileDescriptorSet(file=[fdp])


def message_class_from_fds(fds: descriptor_pb2.FileDescriptorSet, full_name: str) -> type[Message]:
    """Build the message class ``full_name`` from a FileDescriptorSet, in a private pool."""
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(full_name))


@cache
def message_class(model: type[KflogMessage]) -> type[Message]:
    """The protobuf message class kflog writes for ``model``."""
    return message_class_from_fds(file_descriptor_set(model), model.schema_name)


def fill(pb: Message, obj: BaseModel, where: str = "") -> None:
    """Copy the fields of ``obj`` into the empty protobuf message ``pb``.

    Raises
    ------
    ValueError
        Naming the field, if a value does not fit its protobuf type (an int beyond
        64 bits, a string that is not valid UTF-8).
    """
    for p in field_plan(type(obj)):
        value = getattr(obj, p.name)
        if value is None:
            continue
        name = f"{where}{p.name}"
        if p.model is not None:
            if p.repeated:
                container = getattr(pb, p.name)
                for i, item in enumerate(value):
                    fill(container.add(), item, f"{name}.{i}.")
            else:
                sub = getattr(pb, p.name)
                sub.SetInParent()
                fill(sub, value, f"{name}.")
            continue
        try:
            if p.repeated:
                getattr(pb, p.name).extend(value)
            else:
                setattr(pb, p.name, value)
        except (ValueError, TypeError, OverflowError) as exc:
            raise ValueError(f"field {name} = {value!r} does not fit protobuf: {exc}") from exc


def to_dict(pb: Message, model: type[BaseModel]) -> dict[str, Any]:
    """Read the fields of ``model`` from ``pb`` (a message of any version of its schema).

    Fields absent from the file's description (an older schema version) are left out
    so the model's defaults apply; fields unknown to the model are ignored.
    """
    present = pb.DESCRIPTOR.fields_by_name
    out: dict[str, Any] = {}
    for p in field_plan(model):
        if p.name not in present:
            continue
        value = getattr(pb, p.name)
        if p.model is not None:
            if p.repeated:
                out[p.name] = [to_dict(v, p.model) for v in value]
            elif pb.HasField(p.name):
                out[p.name] = to_dict(value, p.model)
            elif p.optional:
                out[p.name] = None
        elif p.repeated:
            out[p.name] = list(value)
        elif p.optional and not pb.HasField(p.name):
            out[p.name] = None
        else:
            out[p.name] = value
    return out
