"""The fault campaign (``rtctl sim faults``): every injectable fault while ENGAGED in motion, one
case per run, and one table of how each ended.

* :mod:`.cases`: the case list (name, backends, how to inject, what is expected);
* :mod:`.virtual`: the runner of the simulated-plant cases, in-process and in virtual time;
* :mod:`.process`: the runner of the cases that need processes (``rtctl serve``, ``rtctl bridge-sim``);
* :mod:`.check`: one checker computing the table's columns from a run's recording and black boxes;
* :mod:`.report`: the Markdown and JSON table.
"""
