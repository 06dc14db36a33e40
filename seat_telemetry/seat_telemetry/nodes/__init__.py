"""The recorder and the Foxglove bridge nodes."""
