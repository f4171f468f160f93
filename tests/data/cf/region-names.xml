<?xml version="1.0"?>
<!-- phalanx's result files use no region names: an empty table for the offline CF checker. -->
<standardized_region_list>
  <version_number>1</version_number>
  <date>2026-12-17</date>
</standardized_region_list>
