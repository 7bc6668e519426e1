# Two self-propelled 24 m sprayers on the Danish sample farm: 200 L/ha, refilled at the farm yard
# (the depot) in 8 minutes, working days of at most 10 hours. Units: km/h, litres per hour, litres.
operation:
  working_width_m: 24
  headland_width_m: 24
  turning_radius_m: 8
  material: apply          # leaves full, runs empty
  rate_per_ha: 200         # litres of spray mix per hectare
  unit: L
  service_time_min: 8      # refilling at the yard
  service_points: depot
# depot: taken from the field file's Point with role "depot" (the farm yard)
vehicles:
  - name: S1               # 3,000 L sprayer
    work_speed_kmh: 10.0
    transfer_speed_kmh: 30.0
    work_fuel_lph: 14.0
    transfer_fuel_lph: 10.0
    capacity: 3000
    shift_h: 10
  - name: S2               # 2,500 L sprayer
    work_speed_kmh: 9.0
    transfer_speed_kmh: 28.0
    work_fuel_lph: 12.0
    transfer_fuel_lph: 9.0
    capacity: 2500
    shift_h: 10
