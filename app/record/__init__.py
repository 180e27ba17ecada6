"""Full-rate recordings (MCAP with JSON-schema channels), the scripted session, re-simulation.

``schema`` names the channels and encodes their messages, ``encode`` is the fast per-period
encoder (a chunk of periods to MCAP Message records), ``writer`` writes MCAP files (in the
caller's thread or in a background writer thread; the measurement and applied torques of every
period come from ``Simulation.advance_captured``), ``session`` drives a simulation through a script
of events and parameter changes and records everything, ``resim`` replays a recording into a
fresh simulation, ``bus`` records a robot on the Zenoh bus, ``reader`` opens recordings.
"""
