"""Base class for every configuration section.

Frozen and ``extra="forbid"`` so that a misspelt key is an error naming the
field, before any work starts.
"""

from pydantic import BaseModel, ConfigDict


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)
