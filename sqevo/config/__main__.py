"""``python -m sqevo.config``: every config key with its default and documentation."""

from sqevo.config.loading import describe_all

print(describe_all())
