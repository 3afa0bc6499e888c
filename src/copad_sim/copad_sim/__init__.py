"""SUMO-based synthesizer of V2X scenes in the DAIR-V2X-Seq layout, with ground truth."""
