"""Backends behind the capability interfaces: ``sim`` and ``hil`` simulate a rig; ``daqmx``, ``ljm`` and
the ``sutter``, ``sensapex`` and ``scientifica`` manipulators drive devices, each imported only when a rig
file chooses it (:func:`~cellpuncture.hardware.backends.device.open_device`, ``open_manipulator``)."""
