# The offline graph that trains an actor: render the training-set design, train at EOS. The
# model file is replaced only by a complete model; an interrupt (EOS before the whole design
# is rendered) writes nothing unless allow_partial=true.
rigrender rig={rig=default} cameras={cameras=helmet-wide} design={design=basic} seed={seed=1}
  ! ferntrain location={out=actor.ferns} stages={stages=7} ferns={ferns=200} depth={depth=5}
    points={points=1200} level={level=3} seed={seed=1} allow-partial={allow_partial=false}
