# A kitchen of ten pieces in one glTF file (y up, as glTF files are), made by
# examples/make_room.py: the cup on the wall unit's open shelf is the object, every other
# node an obstacle.  flexgrasp grasp examples/room/scene.yaml --out room_out
name: example_kitchen
scene_file: room.glb
up: y
units: m
object:
  scene_node: mug_01
