"""Process lifecycle for the distributed runtime: service wrappers and the launcher's supervisor."""
