"""Message types a bag carries, for the messages the fast JointState codec does not cover.

Each :class:`MessageTypes` belongs to one reader and keys its rosbags
typestores by the *definition text*, not by the type name: two bags (or two
files of one bag) that define the same type name differently are each decoded
with their own definition.  A type whose file carries no usable definition is
decoded with the rosbags Jazzy typestore, which is shared but never written
to.
"""
from __future__ import annotations

from cglp_ros.bag.errors import BagError, one_line

__all__ = ['MessageTypes', 'jazzy_typestore']

_JAZZY = None


def jazzy_typestore():
    """Return the rosbags ROS 2 Jazzy typestore (built once, ~0.1 s; read only)."""
    global _JAZZY
    if _JAZZY is None:
        from rosbags.typesys import Stores, get_typestore
        _JAZZY = get_typestore(Stores.ROS2_JAZZY)
    return _JAZZY


class MessageTypes:
    """Decoders for the message types of one reader's bags."""

    def __init__(self):
        self._stores: dict[tuple[str, str, str], object] = {}

    def store_for(self, msgtype: str, definition: tuple[str, str] | None, source: str = ''):
        """Return the typestore that decodes ``msgtype`` as ``definition`` says.

        Parameters
        ----------
        msgtype : str
            ``pkg/msg/Type``.
        definition : tuple of str or None
            ``(encoding, text)`` the file carries for it.
        source : str
            The file, for error messages.

        Raises
        ------
        BagError
            No definition in the file and the type is not a Jazzy type, or the
            definition does not parse.
        """
        where = f'{source}: ' if source else ''
        if definition is not None and definition[0] == 'ros2msg' and definition[1].strip():
            key = (msgtype, *definition)
            store = self._stores.get(key)
            if store is None:
                from rosbags.typesys import Stores, get_types_from_msg, get_typestore
                store = get_typestore(Stores.EMPTY)
                try:
                    store.register(get_types_from_msg(definition[1], msgtype))
                except Exception as exc:  # noqa: BLE001 - rosbags TypesysError, parse errors
                    if msgtype not in jazzy_typestore().fielddefs:
                        raise BagError(f'{where}cannot parse the message definition of '
                                       f'{msgtype}: {one_line(exc)}') from None
                    store = jazzy_typestore()
                self._stores[key] = store
            return store
        store = jazzy_typestore()
        if msgtype not in store.fielddefs:
            raise BagError(f'{where}message type {msgtype} is unknown (not in the Jazzy '
                           'typestore and no definition in the bag)')
        return store

    def deserialize(self, raw: bytes, msgtype: str, definition=None, where: str = ''):
        """Decode one message into a rosbags message object (``where`` names it in errors)."""
        store = self.store_for(msgtype, definition, where)
        try:
            return store.deserialize_cdr(raw, msgtype)
        except Exception as exc:  # noqa: BLE001 - rosbags SerdeError, struct.error, ...
            raise BagError(f'{where}: cannot decode a {msgtype} message: {one_line(exc)}') \
                from None
