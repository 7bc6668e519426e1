# Three tractors on the small synthetic farm with farm roads.
operation:
  working_width_m: 12
  turning_radius_m: 5
vehicles:
  - {name: T1, work_speed_kmh: 9.0, transfer_speed_kmh: 25.0, work_fuel_lph: 36.0, transfer_fuel_lph: 22.0}
  - {name: T2, work_speed_kmh: 7.5, transfer_speed_kmh: 20.0, work_fuel_lph: 28.0, transfer_fuel_lph: 18.0}
  - {name: T3, work_speed_mps: 2.2, transfer_speed_mps: 5.0, work_fuel_lps: 0.008, transfer_fuel_lps: 0.005}
