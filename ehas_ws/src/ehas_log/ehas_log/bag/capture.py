"""Messages taken raw from live subscriptions, with their message info: the recorder's core.

``scripts/record`` (:mod:`.record`) writes what it takes straight into its file; the graph
client (:mod:`ehas_pso_tuner.graph.client`) keeps what it takes during an episode in a
:class:`MessageLog` and writes the log of the episode whose samples gave the ITAE. Both take
each message as its CDR bytes with ``take_message`` (no deserialisation; rclpy's events
executor hands a subscription callback no message info), log it at its DDS reception time with
its DDS source timestamp as publish time and its publication sequence number, and store each
topic's offered QoS profiles as rosbag2 does (docs/logging.md).
"""
import os
import time
from pathlib import Path

from .errors import BagError
from .writer import BagWriter


def take_all(handle, message_class, callback):
    """Take every message waiting in a subscription and call ``callback(data, info)``.

    Parameters
    ----------
    handle : rclpy subscription handle
        ``Subscription.handle`` of a subscription created with ``raw=True``.
    message_class : type
        The subscription's message class.
    callback : callable
        Called with the CDR bytes and rclpy's message info dict of each message.

    Returns
    -------
    int
        Messages taken.
    """
    count = 0
    while True:
        taken = handle.take_message(message_class, True)
        if taken is None:
            return count
        callback(*taken)
        count += 1


def message_times(info):
    """``(log_time_ns, publish_time_ns, sequence)`` of a taken message, as a recording stores it.

    Log time is the DDS reception time (wall clock, ns; the time of this call where the
    middleware gives none), publish time the DDS source timestamp (None where it gives none: the
    writer then uses the log time), sequence the publication sequence number.
    """
    received = info.get('received_timestamp', 0) or time.time_ns()
    published = info.get('source_timestamp', 0) or None
    return received, published, info.get('publication_sequence_number', 0)


def offered_profiles(node, topic):
    """QoS profiles the publishers of ``topic`` offer, one per publisher (what rosbag2 stores)."""
    return [info.qos_profile for info in node.get_publishers_info_by_topic(topic)]


class MessageLog:
    """Messages of several topics as taken from the middleware, for one MCAP log.

    Parameters
    ----------
    types : dict
        Absolute topic name -> message type (``pkg/msg/Name``) of every topic that may be
        logged, in the order the log lists them.
    """

    def __init__(self, types):
        self.types = dict(types)
        #: Topic -> the publishers' offered QoS profiles (set by :meth:`capture_offers`).
        self.offers = {}
        self._messages = []

    def append(self, topic, data, info):
        """Keep one message of ``topic`` taken with ``info`` (see :func:`message_times`)."""
        self._messages.append((*message_times(info), topic, data))

    def capture_offers(self, node):
        """Look up the offered QoS of every topic's publishers now (while the graph runs)."""
        self.offers = {topic: offered_profiles(node, topic) for topic in self.types}

    @property
    def discarded(self):
        """True once :meth:`discard` dropped the messages."""
        return self._messages is None

    def discard(self):
        """Drop the messages (the log will not be written; frees their memory)."""
        self._messages = None

    @property
    def message_counts(self):
        """Dict of topic -> messages kept (topics without messages omitted)."""
        counts = {}
        for _, _, _, topic, _ in self._check_kept():
            counts[topic] = counts.get(topic, 0) + 1
        return counts

    def since(self, start_ns):
        """A log of the same topics holding the messages received at or after ``start_ns``."""
        log = MessageLog(self.types)
        log.offers = dict(self.offers)
        log._messages = [m for m in self._check_kept() if m[0] >= start_ns]
        return log

    def _check_kept(self):
        if self._messages is None:
            raise BagError('the messages of this log were discarded; nothing to write')
        return self._messages

    def write(self, path, metadata=None, compression='zstd'):
        """Write the log to ``path`` atomically, messages in reception order.

        The file is written as ``.NAME.part`` beside ``path`` and renamed over ``path`` once
        finalised (its rosbag2 metadata names ``NAME``), so an interrupted write leaves no
        partial log. Topics without messages and without publishers are left out.

        Parameters
        ----------
        path : str or os.PathLike
            Output ``.mcap`` (replaced if it exists); its directory must exist.
        metadata : dict, optional
            The ``ehas`` metadata record (see :class:`BagWriter`).
        compression : {'zstd', 'lz4', 'none'}

        Returns
        -------
        pathlib.Path
            ``path``.
        """
        messages = sorted(self._check_kept(), key=lambda message: message[0])
        counts = self.message_counts
        path = Path(path)
        temporary = path.with_name(f'.{path.name}.part')
        try:
            with BagWriter(temporary, metadata, compression=compression, overwrite=True,
                           final_name=path.name) as bag:
                for topic, type_name in self.types.items():
                    offers = self.offers.get(topic, [])
                    if offers or counts.get(topic):
                        bag.add_topic(topic, type_name, offers)
                for log_time, publish_time, sequence, topic, data in messages:
                    bag.write(topic, data, log_time, publish_time_ns=publish_time,
                              sequence=sequence)
            os.replace(temporary, path)
        except BaseException:
            temporary.unlink(missing_ok=True)
            raise
        return path
