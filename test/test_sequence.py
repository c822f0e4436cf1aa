"""The recorder's ledger of samples published and never received (ll_recording.core.sequence): a new
writer's first samples missed before matching, a gap within one writer, a restarted writer whose
numbering starts again, a lingering dead writer, a topic with several writers at once."""

from __future__ import annotations

from ll_recording.core.sequence import SequenceLedger


def feed(ledger, topic, seqs, writers):
    return [r for s in seqs if (r := ledger.see(topic, s, lambda: writers)) is not None]


def test_an_unbroken_stream_from_one_loses_nothing():
    led = SequenceLedger()
    assert feed(led, "/odom", range(1, 1001), {"a"}) == []
    assert led.not_received == {} and led.total == 0


def test_a_writer_matched_late_lost_its_first_samples():
    led = SequenceLedger()
    assert feed(led, "/odom", range(38, 60), {"a"}) == [("before_match", 37)]
    assert led.not_received == {"/odom": 37}


def test_a_gap_within_one_writer_is_counted_once_per_sample():
    led = SequenceLedger()
    found = feed(led, "/odom", [*range(1, 11), *range(14, 20), *range(21, 30)], {"a"})
    assert found == [("gap", 3), ("gap", 1)]
    assert led.total == 4


def test_a_restarted_writer_is_a_new_stream_not_a_gap():
    """The old writer sent 1..100 and was killed; the new one was matched at its 156th sample. Its
    numbers are above the old writer's, so only the endpoint list tells the two cases apart: 155
    samples of the new writer, not 55 of the old."""
    led = SequenceLedger()
    assert feed(led, "/cmd", range(1, 101), {"old"}) == []
    # the dead writer still listed beside the new one (its endpoints outlive it for a while)
    assert feed(led, "/cmd", range(156, 300), {"old", "new"}) == [("before_match", 155)]
    assert led.not_received == {"/cmd": 155}
    # and below the old writer's numbers, after the dead one has left the list
    assert feed(led, "/cmd", range(3, 50), {"new2"}) == [("before_match", 2)]
    assert led.not_received == {"/cmd": 157}
    # a restarted writer matched at once loses nothing
    assert feed(led, "/cmd", range(1, 20), {"new2", "new3"}) == []
    assert led.total == 157


def test_several_writers_at_once_are_not_counted_rather_than_miscounted():
    led = SequenceLedger()
    interleaved = [1, 1, 2, 2, 3, 4, 3, 5]
    assert feed(led, "/diagnostics", interleaved, {"sim", "fusion"}) == [("uncounted", 0)]
    assert "/diagnostics" in led.uncounted and led.total == 0
    assert feed(led, "/diagnostics", [40, 90], {"sim", "fusion"}) == []


def test_no_number_from_the_middleware_counts_nothing():
    led = SequenceLedger()
    assert feed(led, "/odom", [None, 0, None], {"a"}) == []
    assert led.streams == {} and led.total == 0


def test_topics_are_counted_apart():
    led = SequenceLedger()
    feed(led, "/a", [5, 6], {"x"})
    feed(led, "/b", [1, 2, 9], {"y"})
    assert led.not_received == {"/a": 4, "/b": 6}
    assert led.total == 10


def test_several_writers_at_the_first_sample_are_not_counted():
    """Whose is a first number of 7 when two writers are listed? Not to be told: not counted."""
    led = SequenceLedger()
    assert feed(led, "/diagnostics", [7, 8], {"sim", "fusion"}) == [("uncounted", 0)]
    assert led.total == 0


def test_the_closing_line_reads_back():
    from ll_recording.core.sequence import CLOSING, format_counts, parse_counts

    counts = {"/thrusters/command": 155, "/a/b": 1}
    log = f"[INFO] [recorder]: closed /tmp/bag: 812 messages; {CLOSING}{format_counts(counts)}\n"
    assert parse_counts(log) == counts
    assert parse_counts("[INFO] [recorder]: closed /tmp/bag: 812 messages\n") == {}
    # the line only: what a log says after it is not the recorder's count
    assert parse_counts(log + "[INFO] [sim_node]: /odom 3 subscribers\n") == counts


def test_a_break_with_the_old_writer_still_listed_is_not_counted():
    """After a restart the dead writer is still listed beside the new one: a later break in the
    numbering cannot be told from a second live writer interleaving, so the topic is not counted."""
    led = SequenceLedger()
    feed(led, "/cmd", range(1, 11), {"old"})
    assert feed(led, "/cmd", [*range(1, 5), 9, 10], {"old", "new"}) == [("uncounted", 0)]
    assert led.total == 0 and "/cmd" in led.uncounted


def test_no_writer_listed_yet_at_the_first_sample_still_counts():
    """The graph may list a writer only after its first sample arrived: the first number counts."""
    led = SequenceLedger()
    assert feed(led, "/odom", [3, 4], set()) == [("before_match", 2)]
    # and a break once its writer has left the list is a gap of the same stream
    assert feed(led, "/odom", [8], set()) == [("gap", 3)]
    assert led.total == 5


def test_a_number_received_again_skips_nothing_and_keeps_the_stream():
    led = SequenceLedger()
    assert feed(led, "/odom", [1, 2, 3, 2, 4, 5], {"a"}) == []
    assert feed(led, "/odom", [5, 6], {"a"}) == []  # the last one again
    assert led.total == 0 and led.streams["/odom"].last == 6


def test_the_recorders_ledger_does_not_count_diagnostics_whose_writers_interleave():
    """/diagnostics has a writer per node. The recorder's own status R1 starts the stream (only R
    listed); A's first sample (A1) comes with A newly listed: a new stream, nothing lost; R2 follows
    A1 in the numbering by chance; then B is listed and A2 breaks the numbering: the plain ledger
    reads it as B's first sample and counts 1 lost, though every sample of R and A came. Stop 31's
    and 32's HIL runs counted "/diagnostics 2" that way. The recorder's ledger (graph_ledger) does
    not count /diagnostics at all; a data topic it counts as before."""
    from ll_recording.core.sequence import graph_ledger

    arrivals = [(1, {"R"}), (1, {"R", "A"}), (2, {"R", "A"}), (2, {"R", "A", "B"})]  # R1, A1, R2, A2
    plain = SequenceLedger()
    assert [plain.see("/diagnostics", s, lambda w=w: w) for s, w in arrivals][-1] == ("before_match", 1)
    led = graph_ledger()
    assert [led.see("/diagnostics", s, lambda w=w: w) for s, w in arrivals] == [None] * 4
    assert led.not_received == {}
    assert feed(led, "/odom", range(38, 60), {"a"}) == [("before_match", 37)]  # the data topics still counted
