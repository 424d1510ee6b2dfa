# Seat (cone) positions in the arm base frame, mm, for armcal_simulate --seats.
seats:
  A: [600, 300, 100]
  B: [400, -500, 300]
  C: [-300, 600, -100]
