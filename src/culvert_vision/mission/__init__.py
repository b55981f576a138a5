"""The mission: hardware interfaces, the behaviour controller and the crash-safe journal."""
