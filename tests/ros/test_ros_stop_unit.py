"""``stop_and_unregister``, the shutdown both ROS nodes share (pure Python: fakes stand in for rospy's topics)."""

import threading

from scannav.ros.topics import stop_and_unregister


class _Topic:
    def __init__(self, log, name):
        self.log, self.name = log, name

    def unregister(self):
        self.log.append(self.name)


def test_it_stops_the_thread_then_unregisters_every_topic_it_was_given():
    log, stop = [], threading.Event()
    thread = threading.Thread(target=lambda: (stop.wait(5.0), log.append("thread done")))
    thread.start()
    stop_and_unregister(stop, thread, [_Topic(log, "sub")], [_Topic(log, "pub a"), None, _Topic(log, "pub b")])
    assert stop.is_set() and not thread.is_alive()
    assert log == ["thread done", "sub", "pub a", "pub b"]  # the thread has stopped before any topic goes


def test_a_node_that_never_started_its_thread_shuts_down():
    log, stop = [], threading.Event()
    stop_and_unregister(stop, None, [], [None, _Topic(log, "pub")])
    assert stop.is_set() and log == ["pub"]
