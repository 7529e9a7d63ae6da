"""The error every configuration check raises: it names the file, the entry and the key."""

from pathlib import Path


class ConfigError(ValueError):
    """
    A hyperparameter file or entry is invalid. The message names the file, the entry and the key.

    :param message: What is wrong and how to fix it
    :param path: The file
    :param env: The entry (env id, ``atari`` or ``default``)
    :param key: The key, dotted for nested keys (``policy_kwargs.activation_fn``)
    """

    def __init__(self, message: str, *, path: str | Path | None = None, env: str | None = None, key: str | None = None):
        self.path = None if path is None else str(path)
        self.env = env
        self.key = key
        self.message = message
        where = [
            part for part in (self.path, None if env is None else f"entry {env!r}", None if key is None else f"key {key!r}")
        ]
        prefix = ", ".join(part for part in where if part)
        super().__init__(f"{prefix}: {message}" if prefix else message)
