"""The paper's experiments reproduced in simulation (``rtctl sim``): closed-loop runs of the
controllers against the in-process plant, their figures of merit, and the reports."""
