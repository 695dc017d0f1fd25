"""What the tools call: capture, replay, zero and the demo, over either bench.

- ``jobs``: ``capture``, ``replay``, ``zero`` and their ``BenchSpec`` / ``JobOutcome``;
- ``simbench``: the in-process simulated bench (controller against the plant, no bus);
- ``linkbench``: a bench over an amplifier link through hil.runtime's ``BenchRun``;
- ``demo``: the main job as files (``hil demo``);
- ``options``: the command-line options and job file shared by the tools;
- ``jobwriter``, ``progress``: the writer a job hands to the recorder, and live progress.

Layering: tools -> jobs -> runtime -> recording / experiments -> sim, drivers,
control -> firmware_protocol.
"""
