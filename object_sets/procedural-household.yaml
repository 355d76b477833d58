# Seeded parametric household shapes built as unions of convex parts (exact hulls, no CoACD).
# An object's shape derives from a stable hash of its id, not from the run seed.
name: procedural-household
description: boxes/packages, cans, bottles, cups, mugs, bowls, plates, tubes, tools
source: {kind: builtin, generator: procedural-household, count: 90}
scale: {rule: keep}
mass: {rule: density, density: 500.0}
categories:
  "*-box": box
  "*-can": can
  "*-bottle": bottle
  "*-cup": cup
  "*-mug": mug
  "*-bowl": bowl
  "*-plate": plate
  "*-tube": tube
  "*-tool": tool
split: {rule: hash}
