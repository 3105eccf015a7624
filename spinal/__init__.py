"""spinal: orchestration of the stereo -> geometry -> solve chain (config, readers, run, record, study, CLI)."""

__version__ = "0.1.0"
