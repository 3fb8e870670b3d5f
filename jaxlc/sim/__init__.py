"""Pure-functional traffic simulation: IDM, MOBIL, lane changes, collisions, rendering."""
