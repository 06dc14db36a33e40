"""Data out of the seat stack's graph: the MCAP recorder node and the Foxglove bridge node
(``nodes/``), with their parameter checks."""
