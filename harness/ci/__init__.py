"""Your own CI: the pytest plugin (`mc_harness`) and values made elsewhere tested as a case
(`check-samples`). JUnit and the GitHub step summary are written by reports/."""
