"""QoS profiles of the cell (imports rclpy).

State, command and candidate streams are reliable with a queue deep enough that a consumer running
late in lock-step never loses a sample; the plan is latched for late joiners; the recorder subscribes
with a deep queue.
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
#: What a publisher of a per-period stream keeps for readers that lag (the recorder, a drawing at normal
#: priority while the control path runs SCHED_FIFO): a reliable writer drops its oldest sample when its
#: history is full, acknowledged or not. With 100 (one tenth of a second) a starved recorder process lost
#: two thirds of joint_states in a real-time run across processes; 2000 is two seconds. Readers keep
#: their own depth (STREAM, RECORDER).
STREAM_PUBLISHER = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.VOLATILE)
RECORDER = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
RECORDER_LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.TRANSIENT_LOCAL)
