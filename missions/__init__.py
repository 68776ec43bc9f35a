"""The bundled missions, SITL scenarios and paper experiments; installed as the package data
``plume_pilot.missions`` (found with ``plume_common.resources``)."""
