"""The QoS profiles of the graph: data and /clock (reliable, KEEP_ALL), our writers' liveliness,
the liveliness probe, /diagnostics (transient-local on our writers)."""

from __future__ import annotations

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

# Data topics and /clock: reliable and KEEP_ALL, on writers and readers, so that nothing recorded is
# ever overwritten. A KEEP_LAST(depth) writer drops the oldest sample for a reader that has fallen
# `depth` behind, and a KEEP_LAST reader drops its own backlog when it wakes up: a recorder stopped
# for 5 s lost a quarter of its samples that way (measured; KEEP_ALL on both ends lost none there;
# a stall past the shared-memory transport's 1 s health check can still lose: docs/faults.md). The
# history grows while a reader stalls (about 1 kB a sample) and shrinks as it catches up. A
# KEEP_LAST reader of ours (any tool) stays compatible: history is not a requested/offered policy.
DATA_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# Our writers also offer liveliness (AUTOMATIC, lease LIVELINESS_LEASE): a process that dies
# without saying goodbye (SIGKILL) is seen as not alive within the lease, long before its endpoints
# leave the discovery graph. Readers keep DATA_QOS (no liveliness requested), so writers that offer
# none (other tools) still match them.
LIVELINESS_LEASE = 1.0  # s
PUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    liveliness=LivelinessPolicy.AUTOMATIC,
    liveliness_lease_duration=Duration(seconds=LIVELINESS_LEASE),
)
CLOCK_QOS = PUB_QOS

# The liveliness probe (sim_node's wait_for): best effort and one deep, so it matches any writer and holds
# nothing; it requests the lease our writers offer, so writers that offer none are not matched
# (and are counted as discovered, as before).
PROBE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
    liveliness=LivelinessPolicy.AUTOMATIC,
    liveliness_lease_duration=Duration(seconds=LIVELINESS_LEASE),
)
# /diagnostics readers: reliable, volatile (they match any writer, ours and other drivers'), KEEP_ALL.
DIAG_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# Our /diagnostics writers: transient-local, the last DIAG_HISTORY statuses. A node's first statuses
# go out while the recorder's reader may not have matched it yet (discovery takes seconds on a
# loaded machine), and a recorder started or restarted after a node
# would never see what the node said before: a transient-local reader (the recorder's, when every
# writer it discovers offers this) gets them from the writer's history. KEEP_LAST bounds that
# history: a reader that falls DIAG_HISTORY statuses behind (minutes at a node's one a second and
# its changes) loses the oldest. A volatile reader (any tool, DIAG_QOS) is still compatible.
DIAG_HISTORY = 100
DIAG_PUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=DIAG_HISTORY,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

# The profiles the topic table names (ll_common.interfaces.Topic.qos), for our writers and readers.
PUBLISHER_QOS = {"data": PUB_QOS, "clock": CLOCK_QOS, "diagnostics": DIAG_PUB_QOS}
SUBSCRIBER_QOS = {"data": DATA_QOS, "clock": DATA_QOS, "diagnostics": DIAG_QOS}
