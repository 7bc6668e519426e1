# Four different tractors for the Danish sample farm (units: km/h and litres per hour).
operation:
  working_width_m: 12
  headland_width_m: 24
  turning_radius_m: 6
# depot: taken from the field file's Point with role "depot" (the farm yard)
vehicles:
  - name: T1            # large tractor, 300 hp
    work_speed_kmh: 9.0
    transfer_speed_kmh: 25.0
    work_fuel_lph: 38.0
    transfer_fuel_lph: 24.0
  - name: T2            # mid-size tractor
    work_speed_kmh: 8.0
    transfer_speed_kmh: 22.0
    work_fuel_lph: 30.0
    transfer_fuel_lph: 20.0
  - name: T3            # older tractor, slow on the road
    work_speed_kmh: 7.0
    transfer_speed_kmh: 18.0
    work_fuel_lph: 27.0
    transfer_fuel_lph: 19.0
  - name: T4            # compact tractor
    work_speed_kmh: 6.5
    transfer_speed_kmh: 20.0
    work_fuel_lph: 18.0
    transfer_fuel_lph: 12.0
