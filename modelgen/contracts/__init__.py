"""The contracts between the runtimes, defined once.

What the C controller, the board program, the C loop library and the Python
side must agree on, as data: the controller's status codes and their severity,
its plausibility limits and fault-tolerance constants, the board supervisor's
states, events, transitions and fault sources, the link's message layouts, and
the sensor model of a potentiometer leg read through the ADC.

One module per party: :mod:`.controller` (status codes, severity, limits),
:mod:`.supervisor`, :mod:`.link`, :mod:`.sensors`; this package exports them
all. :mod:`modelgen.contracts_emit` renders them into C headers (every generated
folder's ``stewart_contracts.h``, ``stewart_board_contracts.h`` and
``stewart_sensors.h``) and into the Python module ``runtime_py/contracts.py``;
nothing else defines them (``tests/test_contracts.py`` greps for copies).
None of it depends on the parameter file: the sensor model's numbers are the
parameters' (``stewart_params.h``), its formula is here.
"""
from __future__ import annotations

from .controller import (CONTROLLER_LIMITS, SEVERITY, STATUSES, WARN_FIRST, WORKED_AROUND,
                         Constant, ConstantGroup, Status)
from .link import (LINK_COMMANDS, LINK_CONSTANTS, LINK_FLAGS, LINK_HEADER, LINK_MESSAGES,
                   LINK_PAYLOADS, LINK_REASONS, LINK_SCENARIOS, LINK_SHARED_FIELDS, LINK_TYPES,
                   WIRE, Field, Message, field_size, link_constant, payload_size)
from .sensors import SENSOR_MODELS, Formula, sensor_model
from .supervisor import SV_EVENTS, SV_FAULT_SOURCES, SV_STATES, SV_TRANSITIONS, Name

__all__ = ["CONTROLLER_LIMITS", "SEVERITY", "STATUSES", "WARN_FIRST", "WORKED_AROUND", "Constant",
           "ConstantGroup", "Status", "LINK_COMMANDS", "LINK_CONSTANTS", "LINK_FLAGS",
           "LINK_HEADER", "LINK_MESSAGES", "LINK_PAYLOADS", "LINK_REASONS", "LINK_SCENARIOS",
           "LINK_SHARED_FIELDS", "LINK_TYPES", "WIRE", "Field", "Message", "field_size",
           "link_constant", "payload_size", "SENSOR_MODELS", "Formula", "sensor_model",
           "SV_EVENTS", "SV_FAULT_SOURCES", "SV_STATES", "SV_TRANSITIONS", "Name"]
