"""A raw subscription that hands every message over with its publisher's GID (rclpy edge).

rmw fills ``rmw_message_info_t.publisher_gid`` for every sample it hands out, but rclpy 7.1
(Jazzy) passes only the timestamps and sequence numbers of that struct to a callback taking
``(msg, msg_info)``, and its events executor takes subscriptions in C++, out of a node's reach.
:class:`GidSubscription` is therefore a :class:`rclpy.waitable.Waitable` around an rclpy
subscription handle that is not registered as a node subscription: both executors
(``SingleThreadedExecutor`` and ``rclpy.experimental.EventsExecutor``) wait on it like on any
waitable, and :meth:`GidSubscription.take_data` takes the serialized message itself with
``rcl_take_serialized_message`` of the ``librcl`` rclpy has loaded (ctypes), which returns the
message info with the GID. The callback gets ``(raw CDR bytes, publisher GID)``.

Structs (rmw / rcutils of ROS 2 Jazzy, ``RMW_GID_STORAGE_SIZE`` = 16)::

    rcutils_allocator_t    {allocate, deallocate, reallocate, zero_allocate, state}
    rcutils_uint8_array_t  {uint8_t *buffer; size_t buffer_length, buffer_capacity; allocator}
    rmw_gid_t              {const char *implementation_identifier; uint8_t data[16]}
    rmw_message_info_t     {int64 source_timestamp, received_timestamp;
                            uint64 publication_sequence_number, reception_sequence_number;
                            rmw_gid_t publisher_gid; bool from_intra_process}
"""
from __future__ import annotations

import ctypes
from collections.abc import Callable
from typing import Optional

import rclpy  # noqa: F401  (loads librcl and librcutils, which _rcl() finds in this process)
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import QoSProfile
from rclpy.type_support import check_is_valid_msg_type
from rclpy.waitable import NumberOfEntities, Waitable

__all__ = ['GID_SIZE', 'GidSubscription', 'GidUnavailable', 'create_gid_subscription']

GID_SIZE = 16               # RMW_GID_STORAGE_SIZE of rmw (Jazzy)
_RET_OK = 0                 # RCL_RET_OK
_RET_TAKE_FAILED = 401      # RCL_RET_SUBSCRIPTION_TAKE_FAILED


class GidUnavailable(RuntimeError):
    """rcl cannot be called from here (no librcl mapped in this process)."""


class _Allocator(ctypes.Structure):
    _fields_ = [('allocate', ctypes.c_void_p), ('deallocate', ctypes.c_void_p),
                ('reallocate', ctypes.c_void_p), ('zero_allocate', ctypes.c_void_p),
                ('state', ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):
    _fields_ = [('buffer', ctypes.POINTER(ctypes.c_uint8)), ('buffer_length', ctypes.c_size_t),
                ('buffer_capacity', ctypes.c_size_t), ('allocator', _Allocator)]


class _Gid(ctypes.Structure):
    _fields_ = [('implementation_identifier', ctypes.c_char_p),
                ('data', ctypes.c_uint8 * GID_SIZE)]


class _MessageInfo(ctypes.Structure):
    _fields_ = [('source_timestamp', ctypes.c_int64), ('received_timestamp', ctypes.c_int64),
                ('publication_sequence_number', ctypes.c_uint64),
                ('reception_sequence_number', ctypes.c_uint64), ('publisher_gid', _Gid),
                ('from_intra_process', ctypes.c_bool)]


_lib = None


def _loaded_library(stem: str) -> str:
    """Path of the shared library ``<stem>.so`` mapped into this process (the one rclpy uses)."""
    with open('/proc/self/maps') as f:
        for line in f:
            path = line.rstrip('\n').split(' ')[-1]
            if path.endswith(f'/{stem}.so'):
                return path
    raise GidUnavailable(f'{stem}.so is not loaded in this process (import rclpy first)')


def _rcl():
    global _lib
    if _lib is None:
        rcl = ctypes.CDLL(_loaded_library('librcl'))
        rcutils = ctypes.CDLL(_loaded_library('librcutils'))
        rcl.rcl_take_serialized_message.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Uint8Array),
                                                    ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
        rcl.rcl_take_serialized_message.restype = ctypes.c_int
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        rcutils.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_Uint8Array), ctypes.c_size_t,
                                                     ctypes.POINTER(_Allocator)]
        rcutils.rcutils_uint8_array_init.restype = ctypes.c_int
        rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_Uint8Array)]
        rcutils.rcutils_uint8_array_fini.restype = ctypes.c_int
        _lib = (rcl, rcutils)
    return _lib


class GidSubscription(Waitable):
    """Raw subscription delivering ``callback(data: bytes, gid: bytes)`` (see the module
    docstring). Create it with :func:`create_gid_subscription`."""

    def __init__(self, node, msg_type, topic: str, callback: Callable[[bytes, bytes], None],
                 qos_profile: QoSProfile, callback_group=None, event_callbacks=None,
                 capacity: int = 1024) -> None:
        group = callback_group or node.default_callback_group
        super().__init__(group)
        rcl, rcutils = _rcl()
        self._take = rcl.rcl_take_serialized_message
        self._fini = rcutils.rcutils_uint8_array_fini
        self.node = node
        self.callback = callback
        check_is_valid_msg_type(msg_type)       # loads the type support, as create_subscription
        with node.handle:
            self.handle = _rclpy.Subscription(node.handle, msg_type, topic,
                                              qos_profile.get_c_qos_profile())
        self.topic_name = self.handle.get_topic_name()
        self._pointer = int(self.handle.pointer)
        self._buf = _Uint8Array()
        alloc = rcutils.rcutils_get_default_allocator()
        if rcutils.rcutils_uint8_array_init(ctypes.byref(self._buf), capacity,
                                            ctypes.byref(alloc)) != _RET_OK:
            raise GidUnavailable('rcutils_uint8_array_init failed')
        self._info = _MessageInfo()
        self._index: Optional[int] = None
        self._ready = False
        self.event_handlers = (event_callbacks or SubscriptionEventCallbacks()) \
            .create_event_handlers(group, self.handle, self.topic_name)

    # -- the Waitable API ----------------------------------------------------------------------
    def __enter__(self):
        self.handle.__enter__()

    def __exit__(self, t, v, tb):
        self.handle.__exit__(t, v, tb)

    def get_num_entities(self) -> NumberOfEntities:
        return NumberOfEntities(num_subs=1)

    def add_to_wait_set(self, wait_set) -> None:
        with self.handle:
            self._index = wait_set.add_subscription(self.handle)

    def is_ready(self, wait_set) -> bool:
        if self._index is not None and wait_set.is_ready('subscription', self._index):
            self._ready = True
        return self._ready

    def take_data(self):
        """One message as ``(bytes, gid)``, or None when there is none."""
        self._ready = False
        with self.handle:
            r = self._take(self._pointer, ctypes.byref(self._buf), ctypes.byref(self._info),
                           None)
        if r == _RET_TAKE_FAILED:
            return None
        if r != _RET_OK:
            raise RuntimeError(f'{self.topic_name}: rcl_take_serialized_message returned {r}')
        return (ctypes.string_at(self._buf.buffer, self._buf.buffer_length),
                bytes(self._info.publisher_gid.data))

    async def execute(self, taken_data) -> None:
        if taken_data is not None:
            self.callback(*taken_data)

    # -- as a subscription ---------------------------------------------------------------------
    def get_publisher_count(self) -> int:
        with self.handle:
            return self.handle.get_publisher_count()

    def destroy(self) -> None:
        for h in self.event_handlers:
            self.node.remove_waitable(h)
            h.destroy()
        self.node.remove_waitable(self)
        self.handle.destroy_when_not_in_use()
        if self._buf.buffer:
            self._fini(ctypes.byref(self._buf))
            self._buf.buffer = None


def create_gid_subscription(node, msg_type, topic: str, callback: Callable[[bytes, bytes], None],
                            qos_profile: QoSProfile, *, callback_group=None,
                            event_callbacks=None) -> GidSubscription:
    """A :class:`GidSubscription` on ``node`` (added to the node with its QoS event handlers)."""
    sub = GidSubscription(node, msg_type, topic, callback, qos_profile, callback_group,
                          event_callbacks)
    node.add_waitable(sub)
    for h in sub.event_handlers:
        node.add_waitable(h)
    return sub

