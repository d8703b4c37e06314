"""Pneu-WREX station: 3-D orthosis, assist-as-needed adaptive control, slacking patient."""
