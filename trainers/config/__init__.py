"""The trainers' one configuration schema (schema.py), its validator (validate.py) and renamed keys."""

from trainers.config.renames import RENAMED_KEYS, renamed_key_problems
from trainers.config.schema import BCConfig, PPOConfig, plain_config, register_schemas
from trainers.config.validate import ConfigError, validate_config

__all__ = ["BCConfig", "PPOConfig", "ConfigError", "RENAMED_KEYS", "plain_config", "register_schemas",
           "renamed_key_problems", "validate_config"]
