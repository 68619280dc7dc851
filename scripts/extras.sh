# Sourced by scripts/setup.sh and scripts/lock.sh: the extras a full set-up installs.
IPD_ZOO_ALL_EXTRAS="train,report,test,bench,rllib,torchrl,tianshou,sb3,render,grid"
