<?xml version="1.0"?>
<!-- phalanx's result files use no area types: an empty table for the offline CF checker. -->
<area_type_table>
  <version_number>1</version_number>
  <date>2026-12-17</date>
</area_type_table>
