# Replay a recorded take in real time over OSC, as if the actor were being tracked now
# (VSeeFace, Blender VMC4B, Unreal VMC4UE…). protocol=raw sends ferncap's own addresses.
# takesrc paces the states on the clock; processing-deadline=0 makes oscsink send each one
# as it comes (BaseSink's default deadline would hold every datagram 20 ms longer).
takesrc location={take} is-live=true
  ! oscsink host={host=127.0.0.1} port={port=39539} protocol={protocol=vmc} processing-deadline=0
