"""Agent models from datasheet parameters (Section 3, equations (3)-(11)).

A rig engineer enters the physical parameters of an actuator (inductance, inertia, piston
area, bulk modulus, ...) instead of the matrices of equation (1). Each actuator type has a
frozen, validated parameter type and a builder that returns an
:class:`~gateway.model.agents.AgentModel`:

=========  ========================  ===================  ======================================
kind       parameters                builder              states (in this order)
=========  ========================  ===================  ======================================
``EMA``    :class:`EMAParameters`    :func:`build_ema`    current, motor speed, position
``EHSA``   :class:`EHSAParameters`   :func:`build_ehsa`   position, velocity, load pressure, spool
``EHA``    :class:`EHAParameters`    :func:`build_eha`    current, motor speed, position,
                                                          velocity, load pressure
=========  ========================  ===================  ======================================

:func:`build_from_parameters` does the same from a plain mapping (a configuration file), and
``paper_parameters_<kind>()`` returns parameters that reproduce the matrices of Section 5.

Conventions shared by all three builders (all in SI units):

* The output ``y = C x`` is the actuator position (the only measured signal, Section 5).
* ``B_f = B_u``: the fault enters where the command does, as in the paper.
* The disturbance ``d`` is the external load: a torque on the motor shaft (EMA, N m) or a force
  on the piston (EHSA, EHA, N). The paper's ``B_d`` columns are exactly ``-1/J`` and ``-1/m``.
* The paper's numbers contain a stiffness term on the position in the force (torque) balance
  that equations (6), (9) and (10) do not show; the builders model the load as a spring plus
  the disturbance, ``F = k_L x + d``, with ``k_L = 0`` allowed (then the position is a free
  integrator and the model is only marginally stable, see ``require_stable``).

One module per actuator kind (:mod:`~gateway.model.actuators.ema`,
:mod:`~gateway.model.actuators.ehsa`, :mod:`~gateway.model.actuators.eha`: parameters and
builder), the checks they share (:mod:`~gateway.model.actuators.common`), the kinds by name
(:mod:`~gateway.model.actuators.kinds`) and the parameter sets, the paper's and scaled
variants (:mod:`~gateway.model.actuators.parameter_sets`). Import the names from here.

The core does no I/O: nothing here reads files or prints.
"""

from __future__ import annotations

from gateway.model.actuators.eha import EHAParameters, build_eha
from gateway.model.actuators.ehsa import EHSAParameters, build_ehsa
from gateway.model.actuators.ema import EMAParameters, build_ema
from gateway.model.actuators.kinds import (
    ActuatorParameters,
    build_from_parameters,
    parameters_from_mapping,
)
from gateway.model.actuators.parameter_sets import (
    paper_parameters,
    paper_parameters_eha,
    paper_parameters_ehsa,
    paper_parameters_ema,
    scaled_parameters,
)

__all__ = [
    "ActuatorParameters",
    "EHAParameters",
    "EHSAParameters",
    "EMAParameters",
    "build_eha",
    "build_ehsa",
    "build_ema",
    "build_from_parameters",
    "paper_parameters",
    "paper_parameters_eha",
    "paper_parameters_ehsa",
    "paper_parameters_ema",
    "parameters_from_mapping",
    "scaled_parameters",
]
