"""YARP-style ports over Eclipse Zenoh: names, typed messages, ports, RPC, registry, router; SeqJoin pairs streams."""
from r1det.bus.config import BusConfig, load_bus_config
from r1det.bus.messages import (
    Annotation,
    AnnotationRequest,
    Bottle,
    DecodeError,
    Detections,
    GroundTruth,
    Image,
    Joints,
    Message,
    decode,
    encode,
    message_type,
)
from r1det.bus.node import BusError, Node
from r1det.bus.ports import InPort, OutPort, PortStats
from r1det.bus.registry import admin, connect, disconnect, find_port, list_ports
from r1det.bus.rpc import RpcClient, RpcError, RpcFailed, RpcReply, RpcServer, parse_reply
from r1det.bus.seqjoin import SeqJoin

__all__ = [
    "BusConfig", "load_bus_config", "Node", "BusError", "InPort", "OutPort", "PortStats", "RpcServer",
    "RpcClient", "RpcError", "RpcFailed", "RpcReply", "parse_reply", "list_ports", "find_port", "connect",
    "disconnect", "admin", "Message", "Image",
    "Detections", "GroundTruth", "Joints", "AnnotationRequest", "Annotation", "Bottle", "DecodeError",
    "encode", "decode", "message_type", "SeqJoin",
]
