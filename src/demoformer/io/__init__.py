"""The bottom of the stack, shared by every stage: atomic files, JSON documents, safetensors
files, run folders (configuration, metrics log) and resumable training state. No stage imports
anything above this package but the configuration."""
