"""Private infrastructure under every layer: devices and batch maps, fused evaluation,
the compile cache, generic argument checks and numeric helpers. It imports nothing
else of wmrjax."""
