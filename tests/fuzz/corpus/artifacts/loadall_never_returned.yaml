# Seat (cone= posit (cone= positions in the ]
, mm, for armcal_simulate --seats.
seats:
  A: [600, 300, 100
